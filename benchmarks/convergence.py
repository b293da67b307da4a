"""Convergence studies of the crosscheck scenarios on every engine and integrator; writes harness/budgets.json.

    .venv/bin/python benchmarks/convergence.py [--scenarios a,b] [--engines e,f] [--integrators all|default]
                                               [--duration 2] [--workers 2] [--raw studies.json]

The same as ``python -m redham.harness.convergence``; see :mod:`redham.harness.convergence`
for the method and :data:`redham.harness.convergence.SAFETY` for the safety factor.
Existing entries of other scenarios are kept (the file is merged).
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from redham.harness.convergence import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
