"""The bridge tests' fixtures, defined in bridge_support.py (which the test modules import their helpers
from: several directories of tests/ have a conftest.py, so ``from conftest import`` would depend on the
order pytest loaded them in)."""
from bridge_support import bridge, peer  # noqa: F401
