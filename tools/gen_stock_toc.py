#!/usr/bin/env python3
"""Generate src/dandelion/sim/stock_toc.py: the param and log TOC of a stock Crazyflie 2.1 build.

Reads a checkout of bitcraze/crazyflie-firmware (a directory with src/, configs/ and the Kconfig files):
1. resolves the Kconfig defaults of ``configs/cf2_defconfig`` (bool symbols with ``default y``, ``select``,
   ``depends on``, choice defaults), so the set of compiled files and ``#ifdef CONFIG_*`` blocks follow the
   stock cf2 build;
2. walks the Kbuild tree from ``src/Kbuild`` and collects the compiled .c files (plus version.vtpl, the
   template of the build's version.c), in link order, which is the TOC order of the firmware's
   ``.param`` / ``.log`` sections;
3. extracts every PARAM_GROUP_START..STOP and LOG_GROUP_START..STOP block: names, types, flags
   (read-only, core, persistent), and for params the default value the firmware answers
   (MISC_GET_DEFAULT_VALUE: the variable's static initializer, 0 for one without).

A default the script cannot evaluate (initializer computed by a function, positional struct initializer
...) is written as 0 and listed in UNRESOLVED_DEFAULTS, so nothing is silently guessed.

    tools/gen_stock_toc.py /path/to/crazyflie-firmware [--release 2026.08 --commit <sha>]
"""
import argparse
import ast
import math
import os
import re
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "..", "src", "dandelion", "sim", "stock_toc.py")

# ------------------------------------------------------------------------------------------- Kconfig
def read(path):
    with open(path, encoding="utf-8", errors="replace") as f:
        return f.read()


def kconfig_files(root):
    for d, _, files in os.walk(root):
        if "/vendor" in d or "/test" in d or "/examples" in d or "/build" in d:
            continue
        for f in files:
            if f.startswith("Kconfig"):
                yield os.path.join(d, f)


def parse_kconfig(root):
    """{name: dict(type, defaults=[(value, cond)], depends=[cond], selects=[(sym, cond)])}, choices."""
    syms, choices = {}, []
    for path in kconfig_files(root):
        cur, choice, ifs = None, None, []
        for raw in read(path).splitlines():
            line = raw.split("#", 1)[0].strip() if not raw.strip().startswith("help") else raw.strip()
            if not line:
                continue
            tok = line.split(None, 1)
            kw, rest = tok[0], (tok[1] if len(tok) > 1 else "")
            if kw in ("config", "menuconfig"):
                cur = syms.setdefault(rest, dict(type=None, defaults=[], depends=list(ifs), selects=[]))
                if choice is not None:
                    choice["members"].append(rest)
            elif kw == "choice":
                choice = dict(members=[], default=None, depends=list(ifs))
                choices.append(choice)
                cur = None
            elif kw == "endchoice":
                choice, cur = None, None
            elif kw == "if":
                ifs.append(rest)
                cur = None
            elif kw == "endif":
                ifs and ifs.pop()
                cur = None
            elif kw in ("menu", "endmenu", "comment", "source", "mainmenu"):
                cur = None
            elif kw in ("bool", "tristate", "string", "int", "hex"):
                if cur is not None:
                    cur["type"] = kw
            elif kw == "default":
                val, _, cond = rest.partition(" if ")
                if cur is not None:
                    cur["defaults"].append((val.strip(), cond.strip() or None))
                elif choice is not None:
                    choice["default"] = val.strip()
            elif kw == "depends" and rest.startswith("on "):
                if cur is not None:
                    cur["depends"].append(rest[3:])
                elif choice is not None:
                    choice["depends"].append(rest[3:])
            elif kw == "select" and cur is not None:
                s, _, cond = rest.partition(" if ")
                cur["selects"].append((s.strip(), cond.strip() or None))
    return syms, choices


def kexpr(expr, env):
    """Evaluate a Kconfig condition (&&, ||, !, =, !=, parentheses) against env {sym: value}."""
    if expr is None:
        return True
    e = expr.replace("&&", " and ").replace("||", " or ")
    e = re.sub(r"!(?!=)", " not ", e)
    e = re.sub(r"(?<![!<>=])=(?!=)", "==", e)

    def sym(m):
        s = m.group(0)
        if s in ("and", "or", "not"):
            return s
        v = env.get(s, "n")
        return repr(v)
    e = re.sub(r"\b[A-Za-z_][A-Za-z0-9_]*\b", sym, e)
    e = e.replace("'y'", "True").replace("'n'", "False")
    try:
        return bool(eval(e, {}, {}))
    except Exception:
        return False


def resolve_config(root, defconfig):
    syms, choices = parse_kconfig(root)
    env = {}
    for line in read(defconfig).splitlines():
        m = re.match(r"CONFIG_(\w+)=(.*)", line.strip())
        if m:
            env[m.group(1)] = "y" if m.group(2) == "y" else m.group(2).strip('"')
    fixed = dict(env)
    for _ in range(20):
        new = dict(fixed)
        for ch in choices:
            if ch["default"] and all(kexpr(d, new) for d in ch["depends"]) and \
                    not any(new.get(m) == "y" for m in ch["members"] if m in fixed):
                for m in ch["members"]:
                    new.setdefault(m, "n")
                new[ch["default"]] = "y"
        for name, s in syms.items():
            if name in fixed or any(name in ch["members"] for ch in choices):
                continue
            if not all(kexpr(d, new) for d in s["depends"]):
                new[name] = "n" if s["type"] in ("bool", "tristate") else ""
                continue
            val = None
            for v, cond in s["defaults"]:
                if kexpr(cond, new):
                    val = v.strip('"')
                    break
            if s["type"] in ("bool", "tristate"):
                val = "y" if val == "y" or (val and kexpr(val, new) and val not in ("n", "name")) else "n"
            new[name] = val if val is not None else ("n" if s["type"] in ("bool", "tristate") else "")
        for name, s in syms.items():
            if new.get(name) == "y":
                for sel, cond in s["selects"]:
                    if kexpr(cond, new):
                        new[sel] = "y"
        if new == env:
            break
        env = new
    return env


# -------------------------------------------------------------------------------------------- Kbuild
def kbuild_files(root, env, rel="src"):
    """The .c files of the build, in link order."""
    path = os.path.join(root, rel, "Kbuild")
    if not os.path.exists(path):
        return []
    out = []
    skip = []
    for line in read(path).splitlines():
        line = line.split("#", 1)[0].strip()
        m = re.match(r"(ifneq|ifeq)\s*\(\$\(CONFIG_(\w+)\),\s*\"?([^\")]*)\"?\)", line)
        if m:
            val = env.get(m.group(2), "")
            eq = val == m.group(3)
            skip.append(eq if m.group(1) == "ifneq" else not eq)
            continue
        if line == "endif":
            skip and skip.pop()
            continue
        if any(skip):
            continue
        m = re.match(r"obj-(y|\$\(CONFIG_(\w+)\))\s*\+=\s*(\S+)", line)
        if not m:
            continue
        if m.group(2) and env.get(m.group(2)) != "y":
            continue
        target = m.group(3)
        if target.endswith("/"):
            out += kbuild_files(root, env, os.path.normpath(os.path.join(rel, target)))
        elif target.endswith(".o"):
            c = os.path.join(rel, target[:-2] + ".c")
            if os.path.exists(os.path.join(root, c)):
                out.append(c)
    return out


# ------------------------------------------------------------------------------- C preprocessing-lite
def strip_comments(text):
    text = re.sub(r"/\*.*?\*/", lambda m: "\n" * m.group(0).count("\n"), text, flags=re.S)
    text = re.sub(r"//[^\n]*", "", text)
    return re.sub(r"\\\n", " ", text)


def cond_value(expr, env, macros):
    e = re.sub(r"defined\s*\(\s*(\w+)\s*\)", lambda m: "1" if is_defined(m.group(1), env, macros) else "0",
               expr)
    e = re.sub(r"defined\s+(\w+)", lambda m: "1" if is_defined(m.group(1), env, macros) else "0", e)
    e = e.replace("&&", " and ").replace("||", " or ")
    e = re.sub(r"!(?!=)", " not ", e)

    def ident(m):
        s = m.group(0)
        if s in ("and", "or", "not"):
            return s
        v = macro_value(s, env, macros)
        return str(v) if isinstance(v, (int, float)) else "0"
    e = re.sub(r"\b[A-Za-z_]\w*\b", ident, e)
    e = re.sub(r"(\d+)[uUlL]+\b", r"\1", e)
    try:
        return bool(eval(e, {}, {}))
    except Exception:
        return False


def is_defined(name, env, macros):
    if name.startswith("CONFIG_"):
        v = env.get(name[7:])
        return v not in (None, "n", "")
    return name in macros


def macro_value(name, env, macros):
    if name.startswith("CONFIG_"):
        v = env.get(name[7:])
        if v == "y":
            return 1
        try:
            return int(v, 0)
        except (TypeError, ValueError):
            return 0
    if name in macros:
        try:
            return evaluate(macros[name], env, macros)
        except Exception:
            return 0
    return 0


def enum_constants(text, macros):
    """Record the constants of each enum (implicit values counted) as macros."""
    for m in re.finditer(r"\benum\b[^{;]*\{([^}]*)\}", text):
        n = 0
        for item in split_args(m.group(1)):
            mm = re.match(r"([A-Za-z_]\w*)\s*(?:=\s*(.+))?$", item.strip(), flags=re.S)
            if not mm:
                continue
            if mm.group(2):
                try:
                    n = int(evaluate(mm.group(2), {}, macros))
                except Exception:
                    pass
            macros.setdefault(mm.group(1), str(n))
            n += 1


def preprocess(text, env, macros):
    """Keep the lines of active #if branches; record #defines (object-like) into macros."""
    out, stack = [], []        # stack of (active, any_taken)
    for line in strip_comments(text).splitlines():
        s = line.strip()
        m = re.match(r"#\s*(\w+)\s*(.*)", s)
        active = all(a for a, _ in stack)
        if m:
            d, arg = m.group(1), m.group(2).strip()
            if d in ("ifdef", "ifndef"):
                v = is_defined(arg.split()[0], env, macros)
                v = v if d == "ifdef" else not v
                stack.append((v, v))
            elif d == "if":
                v = cond_value(arg, env, macros)
                stack.append((v, v))
            elif d == "elif" and stack:
                _, taken = stack.pop()
                v = (not taken) and cond_value(arg, env, macros)
                stack.append((v, taken or v))
            elif d == "else" and stack:
                _, taken = stack.pop()
                stack.append((not taken, True))
            elif d == "endif" and stack:
                stack.pop()
            elif d == "define" and active:
                mm = re.match(r"(\w+)(\([^)]*\))?\s*(.*)", arg)
                if mm and not mm.group(2):
                    macros.setdefault(mm.group(1), mm.group(3).strip())
            elif d == "undef" and active:
                macros.pop(arg, None)
            continue
        if active:
            out.append(line)
    return "\n".join(out)


_C_NAMES = {"M_PI_F": math.pi, "M_PI": math.pi, "M_1_PI": 1 / math.pi, "true": 1, "false": 0,
            "NULL": 0, "UINT8_MAX": 255, "UINT16_MAX": 65535, "UINT32_MAX": 2 ** 32 - 1,
            "INT8_MAX": 127, "INT16_MAX": 32767, "INT32_MAX": 2 ** 31 - 1, "FLT_MAX": 3.4028234663852886e38}
_CASTS = r"\(\s*(?:const\s+)?(?:float|double|u?int(?:8|16|32|64)_t|int|unsigned(?:\s+int)?|bool|uint|" \
         r"char|long|short|[A-Za-z_]\w*_t|[A-Z][A-Za-z]*Type)\s*\)"


def evaluate(expr, env, macros, depth=0):
    """Value of a C constant expression (numbers, macros, casts, arithmetic, radians())."""
    if depth > 20:
        raise ValueError("macro recursion")
    e = expr.strip().rstrip(",")
    e = re.sub(_CASTS, "", e)
    e = re.sub(r"\b(0[xX][0-9a-fA-F]+|\d+)[uUlL]+\b", r"\1", e)
    e = re.sub(r"(\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?[fF]\b",
               lambda m: m.group(0)[:-1], e)
    e = re.sub(r"\b(\d+\.\d*(?:[eE][-+]?\d+)?|\d+[eE][-+]?\d+)[fF]\b", r"\1", e)

    def ident(m):
        s = m.group(0)
        if s in _C_NAMES:
            return repr(_C_NAMES[s])
        if s in ("radians", "degrees", "sqrtf", "sqrt", "powf", "abs", "fabsf"):
            return s
        if s.startswith("CONFIG_"):
            return repr(macro_value(s, env, macros))
        if s in macros:
            return "(" + repr(evaluate(macros[s], env, macros, depth + 1)) + ")"
        raise ValueError(f"unknown name {s}")
    e = re.sub(r"\b[A-Za-z_]\w*\b", ident, e)
    e = e.replace("&&", " and ").replace("||", " or ")
    tree = ast.parse(e, mode="eval")
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            raise ValueError("attribute")
    funcs = {"radians": math.radians, "degrees": math.degrees, "sqrtf": math.sqrt, "sqrt": math.sqrt,
             "powf": math.pow, "abs": abs, "fabsf": abs}
    v = eval(compile(tree, "<c>", "eval"), {"__builtins__": {}}, funcs)
    if isinstance(v, bool):
        v = int(v)
    if not isinstance(v, (int, float)):
        raise ValueError("not a number")
    return v


# ---------------------------------------------------------------------------------- groups and items
def split_args(s):
    args, depth, cur = [], 0, ""
    for ch in s:
        if ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
        if ch == "," and depth == 0:
            args.append(cur.strip())
            cur = ""
        else:
            cur += ch
    args.append(cur.strip())
    return args


def calls(text, prefix):
    """(macro name, [args]) for each call of a macro starting with prefix, in order."""
    for m in re.finditer(r"\b(" + prefix + r"[A-Z_]*)\s*\(", text):
        i, depth = m.end(), 1
        while i < len(text) and depth:
            depth += {"(": 1, ")": -1}.get(text[i], 0)
            i += 1
        yield m.group(1), split_args(text[m.end():i - 1]), m.start()


PARAM_FLAGS = {"PARAM_UINT8": 0x08, "PARAM_INT8": 0x00, "PARAM_UINT16": 0x09, "PARAM_INT16": 0x01,
               "PARAM_UINT32": 0x0A, "PARAM_INT32": 0x02, "PARAM_FLOAT": 0x06, "PARAM_RONLY": 0x40,
               "PARAM_CORE": 0x20, "PARAM_PERSISTENT": 0x100}
LOG_TYPES = {"LOG_UINT8": 1, "LOG_UINT16": 2, "LOG_UINT32": 3, "LOG_INT8": 4, "LOG_INT16": 5,
             "LOG_INT32": 6, "LOG_FLOAT": 7, "LOG_FP16": 8}


def type_bits(expr, table):
    bits = 0
    for tok in re.findall(r"\w+", expr):
        if tok not in table:
            raise ValueError(f"unknown type token {tok}")
        bits |= table[tok]
    return bits


def initializer(text, var, macros=None):
    """The initializer expression of ``var`` (a.b.c member paths through designated initializers;
    a macro that expands to a designated list is expanded)."""
    parts = re.split(r"\.|->", var)
    base = re.sub(r"\[.*", "", parts[0])
    idx = re.search(r"\[(\d+)\]", parts[0])
    m = None
    for m_ in re.finditer(r"(?:^|[\s;{}])(?:static\s+|const\s+|volatile\s+)*[A-Za-z_][\w\s\*]*?\b" + re.escape(base)
                          + r"\s*(\[[^\]]*\])*\s*(=|;)", text, flags=re.M):
        m = m_
        break
    if m is None:
        # one of several declarators: "static uint8_t a = 1, b = 2;"
        m2 = re.search(r"(?:static\s+)?[A-Za-z_]\w*\s+[^;(){}]*?,\s*" + re.escape(base) + r"\s*(=|;|,)", text)
        if m2 is None:
            return None, "declaration not found"
        if m2.group(1) != "=":
            return "0", None
        rest = text[m2.end():]
        return split_args(rest[:rest.index(";")])[0], None
    if m.group(2) == ";":
        return "0", None
    i = m.end()
    while text[i].isspace():
        i += 1
    body = text[i:]
    if body.startswith("{"):
        body = body[:matching(body, 0) + 1]
        for _ in range(5 if macros else 0):
            body = re.sub(r"\b[A-Z_][A-Z0-9_]*\b",
                          lambda mm: macros[mm.group(0)] if mm.group(0) in macros
                          and macros[mm.group(0)].lstrip().startswith(".") else mm.group(0), body)
        if idx:
            elems = split_args(body[1:-1])
            k = int(idx.group(1))
            if k >= len(elems) or not elems[k]:
                return "0", None
            body = elems[k]
        for member in parts[1:]:
            member = re.sub(r"\[.*", "", member)
            if not body.startswith("{"):
                return None, "member of a non-struct initializer"
            found = None
            for a in split_args(body[1:-1]):
                mm = re.match(r"\.\s*" + re.escape(member) + r"\s*=\s*(.*)", a, flags=re.S)
                if mm:
                    found = mm.group(1).strip()
            if found is None:
                if any(a.startswith(".") for a in split_args(body[1:-1]) if a):
                    return "0", None       # designated initializer without this member: zero
                return None, "positional struct initializer"
            body = found
        if body.startswith("{"):
            return None, "aggregate"
        return body, None
    return split_args(body[:body.index(";")])[0], None


def matching(s, i):
    depth = 0
    for j in range(i, len(s)):
        if s[j] == "{":
            depth += 1
        elif s[j] == "}":
            depth -= 1
            if depth == 0:
                return j
    raise ValueError("unbalanced braces")


def pack_default(v, type_code):
    if type_code & 0x0F == 0x06:
        return float(v)
    v = int(v)
    size = {0: 8, 1: 16, 2: 32, 3: 64}[type_code & 0x03]
    v &= (1 << size) - 1
    if not type_code & 0x08 and v >= 1 << (size - 1):
        v -= 1 << size
    return v


def scan(root, files, env):
    macros = {}
    headers = []
    for d, _, fs in os.walk(os.path.join(root, "src")):
        if "/lib/" in d + "/":
            continue
        headers += [os.path.join(d, f) for f in fs if f.endswith(".h")]
    first = [h for h in headers if h.endswith("platform_defaults_cf2.h")] + \
            [h for h in headers if h.endswith("platform_defaults.h")]
    for h in first + sorted(set(headers) - set(first)):
        enum_constants(preprocess(read(h), env, macros), macros)
    params, logs, unresolved = [], [], []
    for rel in files:
        fmacros = dict()
        raw = read(os.path.join(root, rel))
        text = preprocess(raw, env, fmacros)
        enum_constants(text, fmacros)
        fmacros.update({k: v for k, v in macros.items() if k not in fmacros})
        for kind, items in (("PARAM", params), ("LOG", logs)):
            for gm in re.finditer(kind + r"_GROUP_START\s*\(\s*(\w+)\s*\)(.*?)" + kind +
                                  r"_GROUP_STOP\s*\(\s*\1\s*\)", text, flags=re.S):
                group = gm.group(1)
                for macro, args, _ in calls(gm.group(2), kind + "_ADD"):
                    if macro == kind + "_ADD_GROUP":
                        continue
                    if macro == "LOG_ADD_DEBUG" and env.get("DEBUG_LOG_ENABLE") != "y":
                        continue
                    name, addr = args[1], args[2]
                    if kind == "LOG":
                        items.append((group, name, type_bits(args[0], LOG_TYPES), macro == "LOG_ADD_BY_FUNCTION"))
                        continue
                    bits = type_bits(args[0], PARAM_FLAGS) | (0x20 if "CORE" in macro else 0)
                    code = (bits & 0xFF) | (0x10 if bits & 0x100 else 0)
                    default, why = 0, None
                    if macro.startswith("PARAM_ADD_FULL") and len(args) > 4 and args[4] not in ("0", "NULL"):
                        why = "default from a getter function"
                    else:
                        a = addr.strip()
                        if a.startswith("&"):
                            expr, why = initializer(text, a[1:].strip().strip("()"), fmacros)
                            if expr is not None:
                                try:
                                    default = evaluate(expr, env, fmacros)
                                except Exception as exc:
                                    why = f"initializer {expr!r}: {exc}"
                        else:
                            why = f"address {a!r}"
                    if why:
                        unresolved.append((f"{group}.{name}", why))
                        default = 0
                    items.append((group, name, code, bool(bits & 0x100), pack_default(default, code),
                                  "CALLBACK" in macro))
    return params, logs, unresolved


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("firmware", help="crazyflie-firmware checkout")
    ap.add_argument("--release", default="")
    ap.add_argument("--commit", default="")
    ap.add_argument("--out", default=OUT)
    a = ap.parse_args()
    env = resolve_config(a.firmware, os.path.join(a.firmware, "configs", "cf2_defconfig"))
    files = kbuild_files(a.firmware, env)
    vt = os.path.join("src", "utils", "src", "version.vtpl")
    if os.path.exists(os.path.join(a.firmware, vt)):
        files.append(vt)
    params, logs, unresolved = scan(a.firmware, files, env)
    with open(a.out, "w") as f:
        f.write('"""The param and log TOC of a stock Crazyflie 2.1 (cf2_defconfig, no decks needed to list\n'
                "them: every compiled deck driver registers its params), generated by tools/gen_stock_toc.py\n"
                f"from crazyflie-firmware {a.release} ({a.commit}). Do not edit by hand.\n\n"
                "PARAMS: (group, name, TOC type byte (type | 0x10 extended | 0x20 core | 0x40 read-only),\n"
                "         persistent, default value (the static initializer, what MISC_GET_DEFAULT_VALUE\n"
                "         answers), has a change callback)\n"
                "LOGS:   (group, name, log type code, read through a function)\n"
                '"""\n')
        f.write(f"RELEASE = {a.release!r}\nCOMMIT = {a.commit!r}\n\n")
        f.write("PARAMS = [\n")
        for p in params:
            f.write(f"    {p!r},\n")
        f.write("]\n\nLOGS = [\n")
        for lg in logs:
            f.write(f"    {lg!r},\n")
        f.write("]\n\n# Defaults the generator could not evaluate from the source (written as 0).\n"
                "UNRESOLVED_DEFAULTS = {\n")
        for n, why in unresolved:
            f.write(f"    {n!r}: {why!r},\n")
        f.write("}\n")
    print(f"{len(files)} files, {len(params)} params ({len(unresolved)} unresolved defaults), "
          f"{len(logs)} log variables -> {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
