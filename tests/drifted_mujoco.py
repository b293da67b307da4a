"""An installed MuJoCo whose API changed, for the honest-unavailability tests (issue 30).

Named in ``REDHAM_PLUGINS`` (this directory on the path), it removes ``mujoco.mjtIntegrator`` before any
adapter loads, in the command's process and in every worker, as a MuJoCo release that renamed it would:
redham's MuJoCo adapter then fails to import with an AttributeError.  MuJoCo *is* installed, so the
engine is broken, not unavailable: its runs fail with that line and the exit status is 1.
"""
import mujoco

del mujoco.mjtIntegrator
