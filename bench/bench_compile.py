"""What the first run compiles: numba compile time per kernel, from an empty cache.

    python bench/bench_compile.py [--top 15]

Re-runs itself with ``NUMBA_CACHE_DIR`` set to an empty temporary folder (so nothing is
loaded from the cache), trains a model on two short synthetic sessions and recognizes a
third (what ``streamrec demo`` does, smaller), and prints the wall time of that and the
compile time numba reports per kernel (``numba:compile`` events; a kernel's time includes
the helpers it inlines, and nested compiles overlap). Then the same run again on the now
filled cache, for the ratio a new user sees on a first run.
"""

from __future__ import annotations

import argparse
import collections
import os
import subprocess
import sys
import tempfile
import time
from typing import Any


def workload() -> float:
    from streamrec.recognizer import recognize
    from streamrec.synth import synthesize_session
    from streamrec.training.trainer import train

    t0 = time.perf_counter()
    ex = ["squat", "jumping_jack"]
    model = train([synthesize_session(s, exercises=ex, reps=(2, 2)) for s in range(2)])
    rec, _ = synthesize_session(5, exercises=ex, reps=(2, 2))
    recognize(model, rec.positions, rec.times)
    return time.perf_counter() - t0


def child(top: int) -> None:
    from numba.core import event

    with event.install_recorder("numba:compile") as recorder:
        took = workload()
    spent: dict[str, float] = collections.defaultdict(float)
    started: dict[Any, float] = {}
    for ts, e in recorder.buffer:
        d = e.data or {}
        disp = d.get("dispatcher")
        name = f"{disp.py_func.__module__}.{disp.py_func.__name__}" if disp else "?"
        key = (id(disp), str(d.get("args")))
        if e.is_start:
            started[key] = ts
        elif key in started:
            spent[name] += ts - started.pop(key)
    print(f"train + recognize: {took:.1f} s")
    for name, s in sorted(spent.items(), key=lambda kv: -kv[1])[:top]:
        print(f"  {s:7.2f} s  {name}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--top", type=int, default=15)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.top)
        return
    with tempfile.TemporaryDirectory(prefix="numba-cold-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        cmd = [sys.executable, __file__, "--child", "--top", str(args.top)]
        for label in ("cold (empty cache)", "warm (cache filled by the run above)"):
            print(f"\n{label}:", flush=True)
            subprocess.run(cmd, env=env, check=True)


if __name__ == "__main__":
    main()
