"""Benchmark of the command's start-up: `avoid --help`, and `avoid run` to its first map.

1. ``avoid --help``: wall time of the whole process (interpreter, imports, argparse), the
   console script beside this interpreter (``.venv/bin/avoid``). Target: <= 0.3 s.
2. ``avoid run --source sim:aisle --mavlink udpout:127.0.0.1:PORT --set zenoh.listen=
   --duration 3``: the time from just before the process is started to the first
   OBSTACLE_DISTANCE that a pymavlink ``udpin:127.0.0.1:PORT`` listener in this process
   receives (config, imports, the radar source, the detector, the log, the MAVLink link, the
   first frame through the pipeline). Run in a temporary folder, so its log (``./logs``) goes
   there. Target: <= 1.5 s.

Each is run ``--repeats`` times, cold processes one after the other; the best and the median
are printed (the VM's timing noise is large), the verdict is on the best.

    python bench/bench_startup.py [--repeats 5]
"""

import _common  # noqa: F401, E402  (one BLAS thread, the repo on sys.path)

import argparse  # noqa: E402
import os  # noqa: E402
import socket  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink.mavutil is first imported

from pymavlink import mavutil  # noqa: E402

TARGET_HELP_S = 0.3
TARGET_FIRST_MAP_S = 1.5


def avoid_command() -> list[str]:
    """The ``avoid`` console script beside this interpreter, else ``python -m avoid.cli``."""
    script = Path(sys.executable).with_name("avoid")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "avoid.cli"]


def _env() -> dict:
    return {k: v for k, v in os.environ.items() if not k.startswith(("AVOID_", "NOTIFY_"))}


def time_help() -> float:
    t0 = time.perf_counter()
    subprocess.run([*avoid_command(), "--help"], env=_env(), check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def time_first_map(timeout_s: float = 30.0) -> float:
    """Seconds from process start to the first OBSTACLE_DISTANCE on a udpin listener."""
    port = _free_udp_port()
    listener = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
    with tempfile.TemporaryDirectory() as cwd:
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            [
                *avoid_command(),
                "run",
                "--source",
                "sim:aisle",
                "--mavlink",
                f"udpout:127.0.0.1:{port}",
                "--set",
                "zenoh.listen=",
                "--duration",
                "3",
            ],
            cwd=cwd,
            env=_env(),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        try:
            msg = listener.recv_match(type="OBSTACLE_DISTANCE", blocking=True, timeout=timeout_s)
            elapsed = time.perf_counter() - t0
            _, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            listener.close()
    if msg is None:
        raise SystemExit(
            f"no OBSTACLE_DISTANCE within {timeout_s:g} s; avoid run said:\n"
            f"{err.decode(errors='replace')[-2000:]}"
        )
    return elapsed


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    print(f"command: {' '.join(avoid_command())}; {args.repeats} cold runs each")
    ok = True
    for name, fn, target in (
        ("avoid --help", time_help, TARGET_HELP_S),
        ("avoid run -> first OBSTACLE_DISTANCE", time_first_map, TARGET_FIRST_MAP_S),
    ):
        times = [fn() for _ in range(args.repeats)]
        best, median = min(times), statistics.median(times)
        met = best <= target
        ok &= met
        print(
            f"{name:38s} best {best:6.3f} s  median {median:6.3f} s  "
            f"(runs: {', '.join(f'{t:.3f}' for t in times)})  target <= {target:g} s: "
            f"{'MET' if met else 'NOT MET'}"
        )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
