"""dmpctl serve's timing against its limit, the 1 ms control period, in one run.

Three phases on one server (the shipped scene, in this process's main thread; the client in a
thread): idle for ``--seconds`` (the loop's lateness per tick: p50, p99, max, overruns; the drift
of simulated from wall time), ``--commands`` commands sent one after the other (the latency from
the client's send to the first tick that applies it: p50, p99), and a flood of 10,000 hostile
packets while an arm executes a motion (overruns, drift, and whether the motion ended at its
goal). The table gives each figure as a fraction of the period.

    python bench/bench_serve.py [--seconds 60] [--commands 500] [--dynamics pinocchio]

``--dynamics pinocchio``: the controller behind the robot interface, its kinematics and dynamics
from Pinocchio (what a real Darias' controller computes), instead of MuJoCo's forward pass.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import random
import socket
import threading
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from dmpctl.remote import protocol
from dmpctl.remote.client import Client
from dmpctl.remote.protocol import COMMANDS
from dmpctl.remote.server import Server, ServerConfig
from dmpctl.sim import Simulation


def hostile(rng: random.Random, good: list[bytes]) -> bytes:
    kind = rng.randrange(5)
    if kind == 0:
        return rng.randbytes(rng.randint(0, 1400))
    if kind == 1:
        return good[0][:rng.randint(0, len(good[0]) - 1)]
    if kind == 2:
        i = rng.randrange(len(good[1]))
        return good[1][:i] + bytes([good[1][i] ^ 0x10]) + good[1][i + 1:]
    if kind == 3:
        return good[0][:4] + b"\x07" + good[0][5:]
    return protocol.encode_message(COMMANDS["execute"], rng.getrandbits(32), 1, 0, b"\0" * 5000)[rng.randint(0, 4)]


def send_flood(address: tuple[str, int]) -> None:
    """10,000 hostile packets in bursts of 200 (the kernel's receive buffer keeps them all)."""
    rng = random.Random(1)
    good = protocol.encode_message(COMMANDS["status"], 5, 1, 0, protocol.encode_body({"pad": np.zeros(400)}))
    flood = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for k in range(10_000):
        flood.sendto(hostile(rng, good), address)
        if k % 200 == 199:
            time.sleep(0.002)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--commands", type=int, default=500)
    parser.add_argument("--dynamics", choices=("mujoco", "pinocchio"), default="mujoco")
    args = parser.parse_args()
    server = Server(Simulation.load(dynamics=args.dynamics), ServerConfig(port=0))
    url = f"udp://127.0.0.1:{server.address[1]}"
    results: dict[str, object] = {}

    def client() -> None:
        robot = Client(url, timeout=1.0)
        time.sleep(args.seconds)
        idle = robot.status()
        lateness = server.lateness.samples()  # the idle phase's ticks
        results["idle"] = (lateness, idle["counters"]["overruns"], idle["wall_minus_sim_ms"], idle["counters"]["ticks"])
        server.latency.clear()
        for k in range(args.commands):
            robot.stop("left" if k % 2 else "right")
        results["latency"] = server.latency.samples()
        arm = robot.status()["arms"]["left"]
        goal = np.asarray(arm["tcp_position"]) + [0.0, 0.0, 0.05]
        before = robot.status()["counters"]
        reply = robot.cartesian_posture("left", goal, arm["tcp_quaternion"], duration=2.0)
        began = time.monotonic()
        sender = multiprocessing.get_context("spawn").Process(target=send_flood, args=(server.address,))
        sender.start()  # from another process, as an attacker's packets would come
        sender.join()
        flooding = time.monotonic() - began
        robot.wait("left", reply["command_id"], timeout=30)
        time.sleep(0.5)
        after = robot.status()
        reached = float(np.linalg.norm(np.asarray(after["arms"]["left"]["tcp_position"]) - goal))
        results["flood"] = (after["counters"]["overruns"] - before["overruns"], after["wall_minus_sim_ms"],
                            after["counters"]["dropped_total"] - before["dropped_total"], flooding, reached)
        server.stop()

    thread = threading.Thread(target=client, daemon=True)
    thread.start()
    server.serve()
    thread.join()
    lateness, overruns, drift, ticks = results["idle"]  # type: ignore[misc]
    latency = results["latency"]
    f_overruns, f_drift, f_dropped, f_seconds, reached = results["flood"]  # type: ignore[misc]
    period = 1.0
    print(f"dmpctl serve, the shipped scene, the controller's dynamics from {args.dynamics}; "
          f"the limit: the control period ({period:.0f} ms)")
    print(f"{'measure':58} {'value':>12} {'/ period':>9}")
    rows = [
        (f"idle {ticks / 1000:.0f} s: tick lateness p50 (ms)", np.percentile(lateness, 50)),
        ("idle: tick lateness p99 (ms)", np.percentile(lateness, 99)),
        ("idle: tick lateness max (ms)", lateness.max()),
        (f"idle: overruns (ticks > 1 period late, of {len(lateness)})", float(overruns)),
        ("idle: wall minus simulated time at the end (ms)", drift),
        (f"command latency, send to first tick, p50 (ms, {len(latency)} commands)", np.percentile(latency, 50)),
        ("command latency p99 (ms)", np.percentile(latency, 99)),
        (f"flood: 10,000 hostile packets (another process, {f_seconds:.2f} s): overruns", float(f_overruns)),
        ("flood: packets the server dropped and counted", float(f_dropped)),
        ("flood: wall minus simulated time after it (ms)", f_drift),
        ("flood: the motion's end from its goal (mm)", reached * 1e3),
    ]
    for name, value in rows:
        ratio = f"{value / period:9.3f}" if "(ms" in name else ""
        print(f"{name:58} {value:12.3f} {ratio:>9}")


if __name__ == "__main__":
    main()
