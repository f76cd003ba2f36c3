"""Re-record the golden cases of the robust AITSMC (the default controller) with the
current engine; the paper's law and the baselines keep v0.1's samples
(``make_golden_v01.py``).

Run from the repository root: ``python tests/golden/make_golden.py [case …]`` (no case:
all of them). Each case is what ``make_golden_v01.py`` made of the shipped sessions at
the time, rebuilt from today's shipped sessions; ``golden.json`` records which engine
recorded each case (``engine``).
"""

import json
import pathlib
import sys

import numpy as np

from rehab_app import __version__
from rehab_app.engine.runner import SessionRunner
from rehab_app.human import Pulse, condition_from_kind
from rehab_app.plant import Encoder, PlantOptions
from rehab_app.session_files import load_session, session_to_json_data
from rehab_app.subject import Subject

OUT = pathlib.Path("tests/golden")
SESSIONS = pathlib.Path("sessions")
EVERY = 100
COLUMNS = ("t", "q_d_shoulder", "q_d_elbow", "q_shoulder", "q_elbow", "dq_d_shoulder",
           "dq_d_elbow", "dq_shoulder", "dq_elbow", "u_shoulder", "u_elbow", "s_shoulder",
           "s_elbow", "switching_gain", "tau_hum_shoulder", "tau_hum_elbow",
           "tau_ext_shoulder", "tau_ext_elbow", "mode")
"""v0.1's columns."""
METRICS = ("rmse_deg", "rmse_steady_deg", "max_abs_error_deg", "peak_torque_nm",
           "rms_torque_nm", "chattering_nm_per_s", "energy_j", "stopped_at_s")


def cases() -> dict:
    out = {f.stem: (load_session(f), []) for f in sorted(SESSIONS.glob("*.json"))}
    paper = load_session(SESSIONS / "paper-reproduction.json")
    out["paper-pause-resume-stop"] = (paper, [(8000, "pause"), (11000, "resume"),
                                              (20000, "stop")])
    out["paper-emergency-stop"] = (paper, [(15000, "estop")])
    push = Pulse(start_s=12.0, duration_s=0.4, torque_nm=(0.0, 30.0))
    out["paper-push-fault"] = (paper.with_changes(plant=PlantOptions(external=(push,))), [])
    noisy = Encoder(resolution_deg=0.001, noise_std_deg=0.0005)
    out["paper-noisy-encoder"] = (
        paper.with_changes(duration_s=20.0, plant=PlantOptions(encoder=noisy)), [])
    out["large-spastic-deleva"] = (
        paper.with_changes(
            subject=Subject(height_m=1.95, mass_kg=110.0, sex="female",
                            anthropometry="de_leva"),
            condition=condition_from_kind("spastic", severity=1.4), seed=3, duration_s=25.0),
        [])
    return out


def record(session, commands) -> tuple[dict, np.ndarray, np.ndarray]:
    runner = SessionRunner(session, runs_dir=None, keep_samples=True)
    actions = {"pause": runner.pause, "resume": runner.resume,
               "stop": lambda: runner.stop("golden stop"),
               "estop": lambda: runner.emergency_stop("golden emergency stop")}
    for step, what in commands:
        runner.call_at(step, actions[what])
    result = runner.run()
    data = np.column_stack([result.samples[c] for c in COLUMNS])
    n = len(data)
    keep = np.unique(np.concatenate([np.arange(0, n, EVERY), np.arange(max(0, n - 200), n)]))
    entry = {
        "engine": __version__,
        "session": session_to_json_data(session),
        "commands": commands,
        "status": result.status.value,
        "reason": result.reason,
        "steps": result.metrics.steps,
        "metrics": {k: getattr(result.metrics, k) for k in METRICS},
    }
    return entry, keep, data[keep]


def main(names: list[str]) -> None:
    """Re-record the cases ``names`` (all if empty)."""
    index = json.loads((OUT / "golden.json").read_text())
    for name, (session, commands) in cases().items():
        if names and name not in names:
            continue
        entry, rows, samples = record(session, commands)
        np.savez_compressed(OUT / f"{name}.npz", rows=rows, samples=samples,
                            columns=np.array(COLUMNS))
        index[name] = entry
        print(name, entry["status"], entry["reason"], entry["steps"], flush=True)
    for entry in index.values():
        entry.setdefault("engine", "0.1")
    (OUT / "golden.json").write_text(json.dumps(index, indent=1, ensure_ascii=False) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
