"""The venv's pinned packages are its own, whatever Debian Python packages sit beside it.

The venv sees Debian's dist-packages (for rospy, genpy, empy 3). A lab machine often also has Debian's
python3-twisted, python3-autobahn, python3-zope.interface, python3-numpy, ...: every package pinned in
constraints.txt must still import from the venv, at the pinned version. A fresh interpreter imports each
pinned distribution's top-level modules and reports where each came from.
"""
import json
import os
import re
import subprocess
import sys
import textwrap

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def pinned():
    pins = {}
    for line in open(os.path.join(ROOT, "constraints.txt")):
        m = re.match(r"^\s*([A-Za-z0-9_.\-]+)==([^\s#;]+)", line)
        if m:
            pins[m.group(1)] = m.group(2)
    return pins


PROBE = textwrap.dedent(r"""
    import importlib, importlib.metadata as md, json, os, sys, warnings
    warnings.simplefilter("ignore")
    import importlib.machinery, sysconfig
    stdlib_dirs = sorted({sysconfig.get_paths()[k] for k in ("stdlib", "platstdlib")})
    stdlib_names = set(sys.stdlib_module_names) | {n for n in ("test",) if importlib.machinery.PathFinder.find_spec(n, stdlib_dirs)}
    def import_names(dist):
        tops, inits = set(), set()
        for f in dist.files or ():
            parts = f.parts
            if not parts or parts[0] in ("..", "__pycache__") or parts[0].endswith((".dist-info", ".data")):
                continue
            if len(parts) == 1:
                name = parts[0].split(".")[0]
                if parts[0].endswith((".py", ".so")) and name.isidentifier():
                    tops.add((name,))
                continue
            if parts[0] in stdlib_names:
                continue      # a stray directory in a wheel (cflib ships test/): not what it installs
            if parts[0].isidentifier():
                tops.add((parts[0],))
                if parts[-1] == "__init__.py" and len(parts) == 2:
                    inits.add(parts[0])
                if len(parts) == 3 and parts[-1] == "__init__.py" and parts[1].isidentifier():
                    tops.add((parts[0], parts[1]))
        names = []
        for t in sorted(tops):
            if len(t) == 1 and (t[0] in inits or any(len(u) == 1 and u == t for u in tops)):
                if t[0] in inits or not any(len(u) == 2 and u[0] == t[0] for u in tops):
                    names.append(t[0])
            elif len(t) == 2 and t[0] not in inits:
                names.append(".".join(t))     # a namespace package: check its sub-packages
        return names
    out = {}
    for dist_name, version in json.loads(sys.argv[1]).items():
        d = md.distribution(dist_name)
        rec = {"version": d.version, "meta": str(d.locate_file("")), "modules": {}}
        for name in import_names(d):
            try:
                m = importlib.import_module(name)
            except Exception as e:
                rec["modules"][name] = "import failed: %s: %s" % (type(e).__name__, e)
                continue
            where = getattr(m, "__file__", None) or next(iter(getattr(m, "__path__", [])), None)
            rec["modules"][name] = os.path.realpath(where) if where else None
        out[dist_name] = rec
    print(json.dumps(out))
""")


def test_every_pinned_package_imports_from_the_venv():
    pins = pinned()
    assert len(pins) > 20, "constraints.txt lost its pins?"
    proc = subprocess.run([sys.executable, "-c", PROBE, json.dumps(pins)], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True, timeout=300, cwd="/")
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    venv = os.path.realpath(sys.prefix) + os.sep
    assert sys.prefix != sys.base_prefix, "the tests must run on the project's venv"
    problems = []
    for dist, rec in sorted(report.items()):
        if not os.path.realpath(rec["meta"]).startswith(venv):
            problems.append(f"{dist}: installed outside the venv ({rec['meta']}), not by make setup")
        if rec["version"] != pins[dist]:
            problems.append(f"{dist}: metadata says {rec['version']} (from {rec['meta']}), pinned {pins[dist]}")
        if not rec["modules"]:
            problems.append(f"{dist}: no importable module found in its RECORD")
        for name, where in rec["modules"].items():
            if where is None or where.startswith("import failed") or not where.startswith(venv):
                problems.append(f"{dist}: import {name} -> {where}")
    assert not problems, "pinned packages not imported from the venv:\n" + "\n".join(problems)
