"""Every absolute ROS name of the package is spelled once, in src/dandelion/ros/contract.py (docs/design.md
"The ROS interface"). This scans the Python code (src/, nodes/, unity_bridge/, bench/, tools/) for string
literals that start like one of the contract's names (/dandelion/..., /cf..., /vicon/..., /sim/...,
/crazyflie/..., and f-strings of the form f"/{name}/...") and fails on any outside contract.py. Docstrings and
comments may name topics; launch files, msg/ and tests are not scanned (they test the contract).
"""
import ast
import os
import re

import pytest

ROOT = os.path.normpath(os.path.join(os.path.dirname(__file__), "..", ".."))
SCANNED = ["src", "nodes", "unity_bridge", "bench", "tools"]
CONTRACT = os.path.join("src", "dandelion", "ros", "contract.py")
ABSOLUTE = re.compile(r"^/(dandelion|cf\d*|vicon|sim|crazyflie)(/|$|\b(?!_))")


def python_files():
    for d in SCANNED:
        for root, dirs, files in os.walk(os.path.join(ROOT, d)):
            dirs[:] = [x for x in dirs if x not in ("node_modules", "__pycache__")]
            for f in sorted(files):
                p = os.path.join(root, f)
                if f.endswith(".py") or (d == "nodes" and "." not in f):
                    yield p


def spelled_names(source, filename="<string>"):
    """(line, text) of every string literal or f-string in source that spells an absolute ROS name."""
    tree = ast.parse(source, filename=filename)
    skip = set()
    for n in ast.walk(tree):
        body = getattr(n, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr) and \
                isinstance(body[0].value, ast.Constant):
            skip.add(id(body[0].value))                      # a docstring
        if isinstance(n, ast.JoinedStr):
            skip.update(id(v) for v in n.values)             # judged as a whole below
    found = []
    for n in ast.walk(tree):
        if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in skip:
            if ABSOLUTE.match(n.value):
                found.append((n.lineno, n.value))
        elif isinstance(n, ast.JoinedStr) and n.values and isinstance(n.values[0], ast.Constant):
            head = n.values[0].value
            templated = (head == "/" and len(n.values) >= 3 and isinstance(n.values[1], ast.FormattedValue)
                         and isinstance(n.values[2], ast.Constant) and n.values[2].value.startswith("/"))
            if ABSOLUTE.match(head) or templated:            # f"/cf{i}/health", f"/{name}/land"
                found.append((n.lineno, ast.unparse(n)))
    return found


def test_the_scanner_sees_names_and_ignores_prose():
    src = ('"""Reads /dandelion/state."""\n'
           'A = "/dandelion/state"\nB = f"/cf{i}/health"\nC = f"/{n}/land"\nD = "/sim/fault"\n'
           'E = "/sim_crazyflies/uris"\nF = f"{d}/crazyflie.out"\nG = "/vicon/" + s\n# "/cf1/pose"\n')
    got = [line for line, _ in spelled_names(src)]
    assert got == [2, 3, 4, 5, 8], spelled_names(src)


def test_the_scan_covers_the_nodes():
    files = [os.path.relpath(p, ROOT) for p in python_files()]
    assert CONTRACT in files
    assert os.path.join("src", "dandelion", "ros", "swarm_node.py") in files
    assert os.path.join("nodes", "swarm") in files


@pytest.mark.parametrize("path", [p for p in python_files() if os.path.relpath(p, ROOT) != CONTRACT],
                         ids=lambda p: os.path.relpath(p, ROOT))
def test_no_ros_name_outside_the_contract(path):
    found = spelled_names(open(path).read(), path)
    assert not found, (f"{os.path.relpath(path, ROOT)} spells ROS names; take them from "
                       f"dandelion.ros.contract (add them there if new): {found}")


def test_the_contract_spells_them():
    assert spelled_names(open(os.path.join(ROOT, CONTRACT)).read())
