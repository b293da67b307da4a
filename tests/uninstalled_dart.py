"""DART as if not installed, for the honest-unavailability tests (issue 30): named in ``REDHAM_PLUGINS``, it
makes ``import dartpy`` raise ModuleNotFoundError in the command's process and in every worker, so the
DART engine is unavailable (its runs ``unsupported``, judged nowhere), not broken."""
import sys

sys.modules["dartpy"] = None
