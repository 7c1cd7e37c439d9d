"""Keep the venv's own packages first, whatever Debian Python packages are installed beside it.

Installed into the venv's site-packages by `make venv`, and run at every interpreter start by the one-line
``dandelion_venv_first.pth`` next to it.

The venv is made with --system-site-packages, so that Debian's rospy, genpy and empy 3 stay importable, and
its site-packages come before Debian's dist-packages on sys.path. That is enough for ordinary packages, but
not for namespace packages (a directory without ``__init__.py``, such as ``zope``, which holds
zope.interface): Python takes a regular package of the same name anywhere on sys.path over a namespace
portion, and Debian's setuptools-style ``*-nspkg.pth`` files put the namespace module, bound to Debian's
directory, into sys.modules while the system site directory is processed. Either way ``import
zope.interface`` would load Debian's 5.5 instead of the pinned 8.7 (and Twisted then fails to import).

The venv's site directory is processed before the system's, so this runs first: it binds each namespace
package the venv holds to the venv's directory. Debian's nspkg lines find the module already there and only
append their directory after ours, so the venv's portion wins and Debian-only sub-packages stay reachable.
Names of the standard library are left alone (cflib's wheel ships a stray ``test/`` directory that must not
hide the standard ``test`` package).
"""
import importlib.machinery
import importlib.util
import os
import sys
import sysconfig


def bind_namespaces(site_dir: str) -> None:
    stdlib = sorted({sysconfig.get_paths()[k] for k in ("stdlib", "platstdlib")})
    for name in sorted(os.listdir(site_dir)):
        path = os.path.join(site_dir, name)
        if (not name.isidentifier() or name in sys.modules or not os.path.isdir(path)
                or os.path.exists(os.path.join(path, "__init__.py"))):
            continue
        if importlib.machinery.PathFinder.find_spec(name, stdlib) is not None:
            continue      # the standard library's own (e.g. test/) stays first
        spec = importlib.machinery.PathFinder.find_spec(name, [site_dir])
        if spec is None or spec.loader is not None or not spec.submodule_search_locations:
            continue      # not a namespace portion (e.g. a data directory)
        sys.modules[name] = importlib.util.module_from_spec(spec)


bind_namespaces(os.path.dirname(os.path.abspath(__file__)))
