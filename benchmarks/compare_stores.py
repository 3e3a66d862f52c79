"""Compare two stores' tuning results row by row: runs (status, reason, method), gains, metrics, artefacts.

Runs are matched by (log id, loop, kind, window); metrics leave out ``seconds`` (wall time).
Used to show that a refactoring kept behaviour: run ``ddtune demo --home A`` before and
``ddtune demo --home B`` after, then

    python benchmarks/compare_stores.py A/store.db B/store.db
"""

from __future__ import annotations

import json
import sqlite3
import sys

_RUNS = """SELECT l.log_id, d.loop, d.kind, d.window_start, d.window_end, r.id, r.status, r.reason, r.method
           FROM tuning_run r JOIN dataset d ON d.id = r.dataset_id JOIN log l ON l.id = d.log_id"""


def _contents(path: str) -> dict[str, dict]:
    con = sqlite3.connect(path)
    runs, by_id = {}, {}
    for log_id, loop, kind, start, end, run_id, status, reason, method in con.execute(_RUNS):
        key = (log_id, loop, kind, start, end)
        runs[key], by_id[run_id] = (status, reason, method), key
    gains = {
        (*by_id[r], p): (v, lv) for r, p, v, lv in con.execute("SELECT run_id, parameter, value, log_value FROM gain")
    }
    metrics = {(*by_id[r], n): v for r, n, v in con.execute("SELECT run_id, name, value FROM metric") if n != "seconds"}
    artefacts = {by_id[r]: json.loads(d) for r, d in con.execute("SELECT run_id, document FROM run_artefact")}
    return {"runs": runs, "gains": gains, "metrics": metrics, "artefacts": artefacts}


def main(before: str, after: str) -> int:
    a, b = _contents(before), _contents(after)
    different = 0
    for table in a:
        x, y = a[table], b[table]
        keys = set(x) ^ set(y)
        changed = [k for k in set(x) & set(y) if x[k] != y[k]]
        print(f"{table:<10} {len(x):5d} rows, {len(keys)} only on one side, {len(changed)} differ")
        for k in changed[:5]:
            if table == "artefacts":
                fields = sorted(f for f in set(x[k]) | set(y[k]) if x[k].get(f) != y[k].get(f))
                print(f"    {k}: {', '.join(fields)}")
            else:
                print(f"    {k}: {x[k]} → {y[k]}")
        different += len(keys) + len(changed)
    return 1 if different else 0


if __name__ == "__main__":
    raise SystemExit(main(*sys.argv[1:3]))
