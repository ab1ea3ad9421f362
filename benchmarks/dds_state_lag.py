"""How many commands behind the state a controller reads over DDS is, wall clock against lockstep.

The committed Walk1 bundle walks from frame 50 on the DDS simulator in lockstep (each command
advances physics 20 ms), in its own process. ``wall``: the controller on the wall clock
(``UnitreeSdk2Backend``, the code path before the fix); ``lockstep``:
``LockstepSdk2Backend``, on the simulator's clock, waiting for the state of each command. At
every tick the script counts the commands the state read does not reflect yet; on a loaded
machine the wall-clock controller reads states 1-26 commands old and the policy falls, the
lockstep one reads none.

    python benchmarks/dds_state_lag.py --modes wall,lockstep,wall,lockstep

Prints one JSON line per run (lag histogram, time up, simulated time, fall time).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from meshmimic_envs.deploy.backends import unitree_sdk2 as sdk2
from meshmimic_envs.deploy.backends.dds_sim import DdsSimCfg, start_simulator
from meshmimic_envs.deploy.backends.mujoco_sim import SimCfg
from meshmimic_envs.deploy.bundle import load_bundle
from meshmimic_envs.deploy.controller import ControllerCfg, G1Controller, Mode
from meshmimic_envs.deploy.observation import reference_state
from meshmimic_envs.deploy.safety import TICK_S, SafetyCfg
from meshmimic_envs.scenes import load_scene

BUNDLE = "assets/policies/walk1-nostateest"
HZ, FRAME, SECONDS = 50.0, 50, 10.0
DOMAIN = 1


class LagProbe:
    """Passes everything on; at each state read, counts the commands it does not reflect yet."""

    def __init__(self, inner):
        self.inner, self.sent, self.tick0, self.lags = inner, 0, None, []

    def __getattr__(self, name):
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def latest_state(self):
        state = self.inner.latest_state()
        if self.tick0 is None:
            self.tick0 = state.tick
        self.lags.append(self.sent - round((state.tick - self.tick0) * TICK_S * HZ))
        return state

    def send(self, cmd):
        self.inner.send(cmd)
        self.sent += 1


def run(mode: str) -> dict:
    bundle = load_bundle(BUNDLE)
    qpos0, qvel0 = reference_state(load_scene("Walk1").clip, HZ, FRAME)
    cfg = DdsSimCfg(domain_id=DOMAIN, sim=SimCfg(), sync="lockstep", lockstep_command_hz=HZ)
    proc = start_simulator(cfg, qpos0, scene="Walk1", qvel0=qvel0)
    if mode == "wall":
        backend = sdk2.UnitreeSdk2Backend("lo", cfg.domain_id, mocap=False)
    else:
        backend = sdk2.LockstepSdk2Backend("lo", cfg.domain_id, command_hz=HZ, mocap=False)
    probe = LagProbe(backend)
    try:
        backend.wait_for_state(30.0)
        safety = SafetyCfg(stale_timeout_s=0.3)  # the wall-clock run needs the old test's timeout
        ctl = G1Controller(
            bundle,
            probe,
            cfg=ControllerCfg(stand_up_s=0, command_hz=HZ, start_frame=FRAME, safety=safety),
        )
        ctl.start()
        give_up = time.monotonic() + 120.0
        while ctl.mode in (Mode.STAND_UP, Mode.RUN) and time.monotonic() < give_up:
            ctl.run(0.25, start=False)
            if backend.latest_state().tick * TICK_S >= SECONDS:
                break
    finally:
        backend.close()
        record = proc.stop()
    lags, counts = np.unique(np.array(probe.lags), return_counts=True)
    return {
        "mode": mode,
        "ticks": len(probe.lags),
        "lag_histogram": {int(k): int(v) for k, v in zip(lags, counts, strict=True)},
        "time_up_s": ctl.summary()["time_up_s"],
        "final_state": ctl.mode.value,
        "sim_time_s": record.get("sim_time_s"),
        "fell_at_s": record.get("fell_at_s"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", default="wall,lockstep", help="comma-separated: wall, lockstep")
    ap.add_argument("--domain", type=int, default=1, help="DDS domain (one per process: the SDK's)")
    args = ap.parse_args()
    global DOMAIN
    DOMAIN = args.domain
    for mode in args.modes.split(","):
        print(json.dumps(run(mode.strip())), flush=True)


if __name__ == "__main__":
    main()
