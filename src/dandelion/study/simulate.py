"""Synthetic participants: answers drawn from a given 12x12 row-stochastic confusion matrix, written in
the same JSONL format as real sessions, so `analyze` cannot tell them apart (except "simulated": true).

Also builds the shipped example matrix (data/constructed_table_iv.json): CONSTRUCTED to match the
paper's summary figures (mean recognition 70 %, RR 93 % the best pattern, texture recognition soft
98 %, elastic 80 %, rigid 93 %, "right" the best direction at 79 %); it is NOT the paper's Table IV,
whose cells the paper does not print.
"""
import json
import os
import time

import numpy as np

from dandelion.haptics.model import PATTERN_NAMES
from dandelion.study.protocol import (ParticipantLog, StudyError, check_participant, log_path,
                                      participant_seed, trial_order)

HERE = os.path.dirname(os.path.abspath(__file__))
EXAMPLE_CONFUSION = os.path.join(HERE, "data", "constructed_table_iv.json")


def validate_confusion(m, source: str = "confusion") -> np.ndarray:
    """A 12x12 finite, non-negative matrix whose rows sum to 1 (within 1e-6), rows and columns in
    PATTERN_NAMES order; StudyError naming the problem otherwise."""
    try:
        a = np.array(m, dtype=float)
    except (TypeError, ValueError):
        raise StudyError(f"{source}: not a numeric matrix") from None
    n = len(PATTERN_NAMES)
    if a.shape != (n, n):
        raise StudyError(f"{source}: shape {a.shape}, expected ({n}, {n}) in the order {' '.join(PATTERN_NAMES)}")
    if not np.all(np.isfinite(a)):
        r, c = np.argwhere(~np.isfinite(a))[0]
        raise StudyError(f"{source}: non-finite value at row {PATTERN_NAMES[r]}, column {PATTERN_NAMES[c]}")
    if np.any(a < 0):
        r, c = np.argwhere(a < 0)[0]
        raise StudyError(f"{source}: negative value {a[r, c]} at row {PATTERN_NAMES[r]}, column {PATTERN_NAMES[c]}")
    sums = a.sum(axis=1)
    bad = np.flatnonzero(np.abs(sums - 1.0) > 1e-6)
    if bad.size:
        raise StudyError(f"{source}: row {PATTERN_NAMES[bad[0]]} sums to {sums[bad[0]]:.6f}, not 1")
    return a


def load_confusion(path: str) -> np.ndarray:
    """Read a confusion matrix JSON: a list of 12 rows, or {"matrix": [...], "order": [...]}; an
    "order" other than PATTERN_NAMES is refused rather than silently permuted."""
    try:
        with open(path) as f:
            data = json.load(f)
    except FileNotFoundError:
        raise StudyError(f"{path}: does not exist") from None
    except json.JSONDecodeError as exc:
        raise StudyError(f"{path}: not valid JSON: {exc}") from None
    if isinstance(data, dict):
        order = data.get("order")
        if order is not None and list(order) != list(PATTERN_NAMES):
            raise StudyError(f"{path}: order {order} differs from {' '.join(PATTERN_NAMES)}")
        if "matrix" not in data:
            raise StudyError(f"{path}: object without a \"matrix\" key")
        data = data["matrix"]
    return validate_confusion(data, path)


def simulate(confusion: np.ndarray, participants: int, seed: int, out_dir: str, prefix: str = "sim") -> list:
    """Write `participants` complete synthetic sessions into out_dir; returns their file paths.
    Participant k (1-based) is <prefix><k:03d>; its trial order comes from the protocol with the
    participant's default seed mixed with `seed`, its answers from rng([seed, k]). Existing files are
    never overwritten (StudyError)."""
    confusion = validate_confusion(confusion)
    if participants < 1:
        raise StudyError(f"--participants must be >= 1, got {participants}")
    paths = [log_path(out_dir, check_participant(f"{prefix}{k:03d}")) for k in range(1, participants + 1)]
    clash = [p for p in paths if os.path.exists(p)]
    if clash:
        raise StudyError(f"{clash[0]} already exists; results are never overwritten (use another --out)")
    index = {p: i for i, p in enumerate(PATTERN_NAMES)}
    now = time.time()
    for k, path in enumerate(paths, 1):
        pid = f"{prefix}{k:03d}"
        pseed = (participant_seed(pid) ^ (int(seed) * 2654435761)) & 0xFFFFFFFF
        order = trial_order(pseed)
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, k])
        recs = [{"type": "session", "participant": pid, "seed": pseed, "order": order,
                 "patterns": list(PATTERN_NAMES), "repeats": len(order) // len(PATTERN_NAMES),
                 "created_unix": now, "simulated": True},
                {"type": "demo_done", "t_unix": now}]
        for i, presented in enumerate(order):
            answer = PATTERN_NAMES[rng.choice(len(PATTERN_NAMES), p=confusion[index[presented]])]
            recs.append({"type": "trial", "participant": pid, "trial": i, "presented": presented,
                         "answer": answer, "correct": answer == presented, "t_unix": now,
                         "played": {"simulated": True}})
        ParticipantLog(path).append(*recs)
    return paths


# -- the constructed example ---------------------------------------------------------------------

# Texture accuracy a and direction accuracy b per presented pattern; P(answer t', d' | t, d) =
# A(t -> t') * B(d -> d') with the errors spread as below. Chosen so that the summary figures match
# the paper's (see the module docstring); tests/unit/test_study.py checks they do.
_A = {"SF": .98, "SB": .98, "SR": .98, "SL": .98, "EF": .80, "EB": .80, "ER": .80, "EL": .80,
      "RF": .92, "RB": .92, "RR": .97, "RL": .91}
_B = {"SF": .66, "SB": .66, "SR": .66, "SL": .66, "EF": .80, "EB": .80, "ER": .75, "EL": .80,
      "RF": .86, "RB": .86, "RR": .96, "RL": .86}
# where a wrong texture goes (fractions of 1 - a): soft and elastic are the likelier mix-up
_TEX_ERR = {"S": {"E": 0.75, "R": 0.25}, "E": {"S": 0.40, "R": 0.60}, "R": {"E": 0.80, "S": 0.20}}
# where a wrong direction goes: half to the opposite, a quarter to each perpendicular
_OPPOSITE = {"F": "B", "B": "F", "R": "L", "L": "R"}


def constructed_table_iv() -> np.ndarray:
    n = len(PATTERN_NAMES)
    m = np.zeros((n, n))
    for i, p in enumerate(PATTERN_NAMES):
        t, d = p
        a, b = _A[p], _B[p]
        for j, q in enumerate(PATTERN_NAMES):
            tq, dq = q
            pt = a if tq == t else (1 - a) * _TEX_ERR[t][tq]
            pd = b if dq == d else (1 - b) * (0.5 if dq == _OPPOSITE[d] else 0.25)
            m[i, j] = pt * pd
    return m


def write_constructed(path: str = EXAMPLE_CONFUSION) -> None:
    m = constructed_table_iv()
    data = {"note": "CONSTRUCTED example, not the paper's Table IV: a 12x12 confusion matrix (rows = "
                    "presented, columns = answered) built to match the paper's summary figures (mean 70 %, "
                    "RR 93 %, texture soft 98 % / elastic 80 % / rigid 93 %, right 79 % the best direction); "
                    "see dandelion.study.simulate.constructed_table_iv",
            "order": list(PATTERN_NAMES), "matrix": [[round(float(v), 8) for v in row] for row in m]}
    rows = ",\n  ".join(json.dumps(r) for r in data["matrix"])
    with open(path, "w") as f:               # one row a line, so the file reads as the table
        f.write("{\n \"note\": %s,\n \"order\": %s,\n \"matrix\": [\n  %s\n ]\n}\n"
                % (json.dumps(data["note"]), json.dumps(data["order"]), rows))
