"""Golden samples of the v0.1 engine (commit f8206a5).

Written against v0.1's API (``rehab_app.session``, gone since), which had no way to act
at an exact step: hence the wrapped ``_drain_commands`` below. Today's runner does the
same with :meth:`rehab_app.engine.runner.Runner.call_at` (see ``make_golden.py``).
"""

import json
import pathlib

import numpy as np
from rehab_app.session import SessionRunner

from rehab_app import load_session
from rehab_app.controllers import default_config
from rehab_app.human import Pulse, condition_from_kind
from rehab_app.plant import Encoder, PlantOptions
from rehab_app.recording import SAMPLE_COLUMNS
from rehab_app.session_files import session_to_json_data
from rehab_app.subject import Subject

OUT = pathlib.Path("tests/golden")
S = pathlib.Path("sessions")
EVERY = 100
cases = {}
for f in sorted(S.glob("*.json")):
    cases[f.stem] = (load_session(f), [])
paper = load_session(S / "paper-reproduction.json")
for c in ("aitsmc-paper", "itsm", "pd-gravity", "computed-torque", "smc"):
    cases[f"paper-{c}"] = (paper.with_changes(controller=default_config(c)), [])
cases["paper-pause-resume-stop"] = (paper, [(8000, "pause"), (11000, "resume"), (20000, "stop")])
cases["paper-emergency-stop"] = (paper, [(15000, "estop")])
cases["paper-push-fault"] = (
    paper.with_changes(
        plant=PlantOptions(external=(Pulse(start_s=12.0, duration_s=0.4, torque_nm=(0.0, 30.0)),))
    ),
    [],
)
cases["paper-noisy-encoder"] = (
    paper.with_changes(
        duration_s=20.0,
        plant=PlantOptions(encoder=Encoder(resolution_deg=0.001, noise_std_deg=0.0005)),
    ),
    [],
)
cases["large-spastic-deleva"] = (
    paper.with_changes(
        subject=Subject(height_m=1.95, mass_kg=110.0, sex="female", anthropometry="de_leva"),
        condition=condition_from_kind("spastic", severity=1.4),
        seed=3,
        duration_s=25.0,
    ),
    [],
)
index = {}
for name, (session, commands) in cases.items():
    runner = SessionRunner(session, runs_dir=None, keep_samples=True)
    pending = list(commands)
    drain = runner._drain_commands

    def patched(runner=runner, pending=pending, drain=drain):
        while pending and runner._k >= pending[0][0]:
            k, what = pending.pop(0)
            assert runner._k == k, (runner._k, k)
            {
                "pause": runner.pause,
                "resume": runner.resume,
                "stop": lambda: runner.stop("golden stop"),
                "estop": lambda: runner.emergency_stop("golden emergency stop"),
            }[what]()
        drain()

    runner._drain_commands = patched
    result = runner.run()
    data = np.column_stack([result.samples[c] for c in SAMPLE_COLUMNS])
    n = len(data)
    keep = np.unique(np.concatenate([np.arange(0, n, EVERY), np.arange(max(0, n - 200), n)]))
    np.savez_compressed(
        OUT / f"{name}.npz", rows=keep, samples=data[keep], columns=np.array(SAMPLE_COLUMNS)
    )
    m = result.metrics
    index[name] = {
        "session": session_to_json_data(session),
        "commands": commands,
        "status": result.status.value,
        "reason": result.reason,
        "steps": m.steps,
        "metrics": {
            k: m[k]
            for k in (
                "rmse_deg",
                "rmse_steady_deg",
                "max_abs_error_deg",
                "peak_torque_nm",
                "rms_torque_nm",
                "chattering_nm_per_s",
                "energy_j",
                "stopped_at_s",
            )
        },
    }
    print(name, result.status.value, result.reason, m["steps"], m["rmse_deg"], flush=True)
(OUT / "golden.json").write_text(json.dumps(index, indent=1, ensure_ascii=False) + "\n")
