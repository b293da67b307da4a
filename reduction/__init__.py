"""The mathematics of redham: Lie groups, joints, multibody models and their reductions (numpy/scipy only)."""
