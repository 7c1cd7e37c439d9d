"""Which Python warnings a dandelion process prints: its own, not those of the libraries under it.

Two things fill a launch log with warnings that are not ours:
- cflib's ``__init__`` calls ``warnings.simplefilter('always', DeprecationWarning)`` for the whole process, so
  once cflib is imported every deprecation in every library is printed each time it happens (rospy's
  receive threads call ``Condition.notifyAll()`` on every registration: dozens of lines a launch);
- ``python -W`` or ``PYTHONWARNINGS`` may turn deprecations on for a debugging session.

``import_cflib`` imports cflib without letting it change the filters; ``install`` (called when
``dandelion.ros`` or ``unity_bridge``'s node is imported, so only in our own processes) hides deprecation
warnings raised by other packages' code and shows ours once per place. Warnings of other categories
(RuntimeWarning, UserWarning, ...) are left as Python shows them: they may name a real problem.
"""
import importlib
import warnings

OUR_MODULES = r"(dandelion|unity_bridge)(\..*)?$"
_NOT_OURS = r"(?!(dandelion|unity_bridge)(\.|$))"
_DEPRECATIONS = (DeprecationWarning, PendingDeprecationWarning)


def install() -> None:
    """Hide deprecation warnings from code outside dandelion and unity_bridge; show ours once per place.
    Idempotent: the filters go in once however often it is called."""
    for category in _DEPRECATIONS:
        for action, module in (("ignore", _NOT_OURS), ("default", OUR_MODULES)):
            warnings.filterwarnings(action, category=category, module=module, append=False)
    # filterwarnings moves an existing identical filter to the front instead of adding a copy.


def import_cflib(name: str = "cflib.crtp"):
    """Import a cflib module (and so cflib itself) with the process's warning filters kept as they were."""
    with warnings.catch_warnings():
        return importlib.import_module(name)
