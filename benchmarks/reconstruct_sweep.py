"""Reconstruction sweep: every climbing sequence x windows x person scales x noise levels x seeds.

Each case is a synthetic monocular capture (``climb_capture``: 320x240, 30 fps, a window of
``WINDOW`` mocap frames) reconstructed by ``reconstruct()`` with its defaults; every metric of the
report is kept, with the scale each stage gives (initial, aligned, final) against the true one.

The sweep has two parts, fixed here before any result was looked at (issue 20, point 5):

* ``tune`` (30 cases): mocap windows starting at ``TUNE_STARTS``, person scales ``TUNE_SCALES``,
  seeds 0-29. Failure modes were looked for, and fixes checked, on this part only.
* ``held`` (15 cases): other windows (``HELD_STARTS``, no overlap with the tuning windows), other
  person scales (``HELD_SCALES``) and seeds 100-114; run only to report, never to tune (looked at
  in detail in the third session: h02 and h11 were diagnosed, so it no longer counts as unseen).
* ``fresh`` (15 cases, ``n00``-``n14``): a second held-out part drawn by a stated rule
  (:func:`fresh_cases`) in the fourth session before any of it was rendered; run once, with the
  final code.

The unknown depth scale ``k`` is drawn from each seed (U(0.6, 1.6), as ``meshmimic capture synth``
does); the person scale multiplies the person and the boxes about the origin (the camera keeps its
metric distance).

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/reconstruct_sweep.py --out /tmp/rec_sweep \
        --plot docs/img/reconstruct_sweep.png

``--part tune|held|all`` picks the part, ``--cases ID ...`` single cases (e.g. ``t07``);
``--stages`` also scores the raw and alignment-only results of each case (per-stage errors).
Captures are cached in ``OUT/captures`` (delete it to re-render).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np

from meshmimic_envs.reconstruct.config import LEGACY_SETTINGS

WINDOW = 360
"""Mocap frames (120 Hz) per capture: 3 s, 90 video frames at 30 fps."""
NOISES = ("low", "medium", "high")
TUNE_STARTS = (0, 800, 1600)
TUNE_SCALES = (0.7, 0.85, 1.0, 1.2, 1.5)
HELD_STARTS = (400, 1200, 1920)
HELD_SCALES = (0.75, 0.9, 1.1, 1.3, 1.45)
FRESH_SEED = 20261220
"""Seed of the draw of the ``fresh`` part (issue 20, fourth session; see :func:`fresh_cases`)."""
SEQUENCE_FRAMES = (2801, 2423, 3011, 2401, 2303)
"""Mocap frames of climb/0-4 (120 Hz), the range the fresh windows are drawn from."""


@dataclass(frozen=True)
class Case:
    id: str
    part: str
    sequence: int
    start: int
    person_scale: float
    noise: str
    seed: int

    @property
    def frames(self) -> tuple[int, int]:
        return self.start, self.start + WINDOW


def fresh_cases() -> list[Case]:
    """The 15 cases of the second held-out part (``fresh``, ids ``n00``-``n14``), drawn by a rule
    written down before any of them was rendered (issue 20, fourth session: the first held-out
    part had been looked at by then): one per sequence and noise level; with
    ``numpy.random.default_rng(FRESH_SEED)``, per case in id order, the window's start uniform on
    the sequence's mocap frames (a multiple of 20), redrawn until it overlaps every window of the
    other two parts by at most half its length (180 frames), the person scale uniform on
    [0.7, 1.5] (two decimals); seeds 200-214 (the depth scale and every corruption)."""
    rng = np.random.default_rng(FRESH_SEED)
    out = []
    for c in range(15):
        seq, noise = c // 3, NOISES[c % 3]
        while True:
            start = 20 * int(rng.integers(0, (SEQUENCE_FRAMES[seq] - WINDOW) // 20 + 1))
            overlap = max(
                max(0, min(start, t) + WINDOW - max(start, t)) for t in TUNE_STARTS + HELD_STARTS
            )
            if overlap <= WINDOW // 2:
                break
        scale = round(float(rng.uniform(0.7, 1.5)), 2)
        out.append(Case(f"n{c:02d}", "fresh", seq, start, scale, noise, 200 + c))
    return out


def cases() -> list[Case]:
    """The 60 cases: 30 tuning (2 per sequence and noise level), 15 held out (1 each) and 15 of
    the second held-out part (:func:`fresh_cases`)."""
    out = []
    for c in range(30):
        seq, noise = c // 6, NOISES[(c // 2) % 3]
        out.append(Case(f"t{c:02d}", "tune", seq, TUNE_STARTS[c % 3], TUNE_SCALES[c % 5], noise, c))
    for c in range(15):
        seq, noise = c // 3, NOISES[c % 3]
        start = HELD_STARTS[(c + c // 3) % 3]
        out.append(Case(f"h{c:02d}", "held", seq, start, HELD_SCALES[c % 5], noise, 100 + c))
    return out + fresh_cases()


COLUMNS = (
    ("w_mpjpe_m", "W-MPJPE mm", 1e3),
    ("wa_mpjpe_m", "WA-MPJPE mm", 1e3),
    ("root_error_m", "root mm", 1e3),
    ("abs_scale_error", "scale err %", 1e2),
    ("scene_chamfer_m", "scene Chamfer cm", 1e2),
    ("scene_chamfer_points_m", "scene Chamfer (to points) cm", 1e2),
    ("penetration_frames_1cm", "pen > 1 cm %", 1e2),
    ("truth_penetration_frames_1cm", "truth pen > 1 cm %", 1e2),
    ("penetration_excess_frames_1cm", "excess pen > 1 cm %", 1e2),
    ("penetration_clear_frames_1cm", "pen > 1 cm where the truth is clear %", 1e2),
    ("penetration_mean_m", "pen mean mm", 1e3),
    ("floating_m", "floating mm", 1e3),
    ("foot_skating_mps", "foot skate cm/s", 1e2),
    ("frames_per_s", "frames/s", 1.0),
    ("cpu_ms_per_frame", "CPU ms/frame", 1.0),
)


def capture(case: Case, folder: Path):
    """The case's bundle (rendered once, then loaded from ``folder``)."""
    from meshmimic_envs.capture import CaptureBundle, save_synthetic_truth
    from meshmimic_envs.capture.synthetic import climb_capture

    if not (folder / "truth" / "truth.npz").is_file():
        bundle, motion, terrain, truth = climb_capture(
            case.sequence,
            frames=case.frames,
            noise=case.noise,
            seed=case.seed,
            person_scale=case.person_scale,
        )
        bundle.save(folder)
        save_synthetic_truth(folder, motion, terrain, truth)
    return CaptureBundle.load(folder)


def _scored(report: dict) -> dict:
    m = dict(report["metrics"])
    m["abs_scale_error"] = abs(m["scale_error"])
    return m


PRESETS = {
    "default": {},
    "legacy": dict(LEGACY_SETTINGS),
    "keypoints": {**LEGACY_SETTINGS, "init_pose": "keypoints"},
}
"""Named settings of ``--cfg``: the defaults (issue 20's robust settings), the defaults before
issue 20 (``legacy``) and those with the keypoint initial pose alone (``keypoints``, the first
issue-20 session's sweep; docs/reconstruct.md, "Robustness sweep")."""


def run_case(case: Case, out: Path, stages: bool, cfg: dict) -> dict:
    from meshmimic_envs.reconstruct import ReconstructCfg
    from meshmimic_envs.reconstruct.metrics import penetration_excess
    from meshmimic_envs.reconstruct.reconstruct import reconstruct

    bundle = capture(case, out / "captures" / case.id)
    true_s = float(bundle.truth.scale)
    cpu0 = time.process_time()
    motion, _, report = reconstruct(bundle, ReconstructCfg(**cfg))
    cpu_s = time.process_time() - cpu0  # this process's CPU time: less affected by the load
    row = {**vars(case), "true_scale": true_s, "cfg": cfg}
    row.update(_scored(report))
    row.update(penetration_excess(motion, bundle.truth.terrain(), bundle.truth.motion()))
    row["frames_per_s"] = report["timings"]["frames_per_s"]
    row["cpu_s"] = cpu_s
    row["cpu_frames_per_s"] = bundle.num_frames / max(cpu_s, 1e-9)
    row["cpu_ms_per_frame"] = 1e3 * cpu_s / bundle.num_frames
    row["timings"] = report["timings"]
    row["stages"] = {
        k: report.get(k) for k in ("scale_init", "scale_align", "scale", "scale_hypotheses")
    }
    row["stages"].update(
        {k: report[k] for k in ("terrain", "background_points", "contact_pairs") if k in report}
    )
    row["stages"].update(report.get("checks", {}))
    if stages:
        for mode in ("raw", "align"):
            _, _, rep = reconstruct(bundle, ReconstructCfg(**cfg), mode=mode)
            row["stages"][mode] = {
                k: v
                for k, v in _scored(rep).items()
                if k in ("w_mpjpe_m", "wa_mpjpe_m", "abs_scale_error", "scene_chamfer_m")
            }
    return row


def _timed_case(case: Case, out: Path, stages: bool, cfg: dict) -> tuple[dict, float]:
    t0 = time.perf_counter()
    return run_case(case, out, stages, cfg), time.perf_counter() - t0


def summary(rows: list[dict]) -> dict:
    """Medians and worst values of the goals' metrics, and the penetration share per noise."""

    def col(key):
        x = np.array([r[key] for r in rows if r.get(key) is not None], float)
        return x[np.isfinite(x)]  # NaN: undefined for that case (no frame where the truth is clear)

    out = {"cases": len(rows)}
    for key, _, _ in COLUMNS:
        x = col(key)
        if len(x):
            out[key] = {"median": float(np.median(x)), "max": float(x.max()), "min": float(x.min())}
    for key in (
        "penetration_frames_1cm",
        "penetration_excess_frames_1cm",
        "penetration_clear_frames_1cm",
    ):
        out[f"{key}_by_noise"] = {
            n: float(np.nanmean([r.get(key, np.nan) for r in rows if r["noise"] == n]))
            for n in NOISES
            if any(r["noise"] == n for r in rows)
        }
    return out


GOALS = (
    ("median W-MPJPE <= 40 mm", lambda s: s["w_mpjpe_m"]["median"] <= 0.040),
    ("worst W-MPJPE <= 80 mm", lambda s: s["w_mpjpe_m"]["max"] <= 0.080),
    ("median WA-MPJPE <= 25 mm", lambda s: s["wa_mpjpe_m"]["median"] <= 0.025),
    ("median scene Chamfer <= 3 cm", lambda s: s["scene_chamfer_m"]["median"] <= 0.03),
    (
        "median scene Chamfer (to points, the earlier estimator) <= 3 cm",
        lambda s: s.get("scene_chamfer_points_m", {"median": np.inf})["median"] <= 0.03,
    ),
    (
        "pen > 1 cm <= 5 % at every noise level",
        lambda s: max(s["penetration_frames_1cm_by_noise"].values()) <= 0.05,
    ),
    (
        "excess pen > 1 cm <= 5 % at every noise level",
        lambda s: max(s["penetration_excess_frames_1cm_by_noise"].values()) <= 0.05,
    ),
    (
        "pen > 1 cm where the truth is clear <= 5 % at every noise level",
        lambda s: max(s["penetration_clear_frames_1cm_by_noise"].values()) <= 0.05,
    ),
    ("end to end >= 30 frames/s", lambda s: s["frames_per_s"]["median"] >= 30.0),
    (
        "end to end >= 30 frames/s of CPU time",
        lambda s: 1e3 / s.get("cpu_ms_per_frame", {"median": float("inf")})["median"] >= 30.0,
    ),
)


def table(rows: list[dict]) -> str:
    head = "| case | seq | window | person scale | noise | true scale |"
    head += " " + " | ".join(c[1] for c in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (6 + len(COLUMNS))]
    for r in rows:
        vals = ["n/a" if r.get(k) is None else f"{m * r[k]:.1f}" for k, _, m in COLUMNS]
        lines.append(
            f"| {r['id']} | {r['sequence']} | {r['start']}:{r['start'] + WINDOW} | "
            f"{r['person_scale']:.2f} | {r['noise']} | {r['true_scale']:.3f} | "
            + " | ".join(vals)
            + " |"
        )
    return "\n".join(lines)


def summary_table(parts: dict[str, dict]) -> str:
    lines = [
        "| part | cases | W-MPJPE mm median / worst | WA-MPJPE mm median | scene Chamfer cm median"
        " / worst | (to points) | scale err % median / worst | pen > 1 cm % low / medium / high"
        " | excess pen > 1 cm % low / medium / high | pen > 1 cm where the truth is clear %"
        " low / medium / high | foot skate cm/s median | frames/s median | CPU ms/frame median |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, s in parts.items():
        pen = s["penetration_frames_1cm_by_noise"]
        exc = s["penetration_excess_frames_1cm_by_noise"]
        clr = s.get("penetration_clear_frames_1cm_by_noise", {})
        lines.append(
            f"| {name} | {s['cases']} | {1e3 * s['w_mpjpe_m']['median']:.1f} / "
            f"{1e3 * s['w_mpjpe_m']['max']:.1f} | {1e3 * s['wa_mpjpe_m']['median']:.1f} | "
            f"{1e2 * s['scene_chamfer_m']['median']:.2f} / {1e2 * s['scene_chamfer_m']['max']:.2f}"
            f" | {1e2 * s.get('scene_chamfer_points_m', {}).get('median', np.nan):.2f}"
            f" | {1e2 * s['abs_scale_error']['median']:.2f} / "
            f"{1e2 * s['abs_scale_error']['max']:.2f} | "
            + " / ".join(f"{1e2 * pen.get(n, float('nan')):.1f}" for n in NOISES)
            + " | "
            + " / ".join(f"{1e2 * exc.get(n, float('nan')):.1f}" for n in NOISES)
            + " | "
            + " / ".join(f"{1e2 * clr.get(n, float('nan')):.1f}" for n in NOISES)
            + f" | {1e2 * s['foot_skating_mps']['median']:.1f} | "
            f"{s['frames_per_s']['median']:.1f} | "
            + (f"{s['cpu_ms_per_frame']['median']:.1f}" if "cpu_ms_per_frame" in s else "n/a")
            + " |"
        )
    return "\n".join(lines)


def plot(rows: list[dict], path: Path, before: list[dict] | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    metrics = (
        ("w_mpjpe_m", "W-MPJPE (mm)", 1e3, (40, 80)),
        ("wa_mpjpe_m", "WA-MPJPE (mm)", 1e3, (25,)),
        ("scene_chamfer_m", "scene Chamfer (cm)", 1e2, (3,)),
        ("penetration_excess_frames_1cm", "frames > 1 cm deeper than the truth (%)", 1e2, (5,)),
    )
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.8))
    colours = {"low": "tab:green", "medium": "tab:orange", "high": "tab:red"}
    for ax, (key, label, mult, goals) in zip(axes, metrics, strict=True):
        sets = [("after", rows, 1.0)] + ([("before", before, 0.25)] if before else [])
        for _, rs, alpha in sets:
            for r in rs:
                if r.get(key) is None:
                    continue
                ax.scatter(
                    r["person_scale"] + {"tune": -0.012, "held": 0.012}.get(r["part"], 0.0),
                    mult * r[key],
                    c=colours[r["noise"]],
                    marker={"tune": "o", "held": "^"}.get(r["part"], "s"),
                    alpha=alpha,
                    s=22,
                    edgecolors="none",
                )
        for g in goals:
            ax.axhline(g, color="k", lw=0.8, ls="--")
        ax.set(xlabel="person scale", ylabel=label)
        if before:
            ax.set_yscale("symlog", linthresh=10 if mult == 1e3 else 1)
    handles = [
        plt.Line2D([], [], ls="", marker="o", color=c, label=n) for n, c in colours.items()
    ] + [
        plt.Line2D([], [], ls="", marker="o", color="grey", label="tuning"),
        plt.Line2D([], [], ls="", marker="^", color="grey", label="held out"),
        plt.Line2D([], [], ls="", marker="s", color="grey", label="fresh held out"),
    ]
    if before:
        handles.append(
            plt.Line2D([], [], ls="", marker="o", color="grey", alpha=0.25, label="before (faint)")
        )
    axes[0].legend(handles=handles, fontsize=7, loc="upper left")
    fig.suptitle("Reconstruction sweep (dashed: goals)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/reconstruct_sweep"))
    ap.add_argument("--part", choices=("tune", "held", "fresh", "all"), default="all")
    ap.add_argument("--cases", nargs="*", default=None, help="case ids (t00..t29, h00..h14)")
    ap.add_argument("--stages", action="store_true", help="also score raw and alignment only")
    ap.add_argument("--plot", type=Path, default=None, help="PNG of the sweep (docs/img/...)")
    ap.add_argument("--before", type=Path, default=None, help="a previous sweep.json to compare")
    ap.add_argument("--json", default="sweep.json", help="file name of the results in OUT")
    ap.add_argument(
        "--cfg",
        default="default",
        help="a preset (" + ", ".join(PRESETS) + ") or a JSON dict of ReconstructCfg fields",
    )
    ap.add_argument(
        "--workers",
        type=int,
        default=1,
        help="cases in parallel processes (frames/s is then not a one-core figure)",
    )
    args = ap.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    from tqdm import tqdm

    todo = [
        c
        for c in cases()
        if (args.part == "all" or c.part == args.part) and (not args.cases or c.id in args.cases)
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    cfg = PRESETS[args.cfg] if args.cfg in PRESETS else json.loads(args.cfg)
    job = partial(_timed_case, out=args.out, stages=args.stages, cfg=cfg)
    if args.workers > 1:
        import multiprocessing

        pool = multiprocessing.get_context("spawn").Pool(args.workers)
        results = pool.imap(job, todo)
    else:
        pool, results = None, map(job, todo)
    bar = tqdm(zip(todo, results, strict=True), total=len(todo), desc="sweep", unit="case")
    for case, (row, dt) in bar:
        st = row["stages"]
        tqdm.write(
            f"{case.id} climb/{case.sequence} {case.frames} x{case.person_scale} {case.noise}: "
            f"W {1e3 * row['w_mpjpe_m']:.0f} WA {1e3 * row['wa_mpjpe_m']:.0f} mm, chamfer "
            f"{1e2 * (row['scene_chamfer_m'] or np.nan):.1f} cm, pen "
            f"{1e2 * row['penetration_frames_1cm']:.0f} % (excess "
            f"{1e2 * row['penetration_excess_frames_1cm']:.0f} %), scale {row['true_scale']:.3f}"
            f" init {st['scale_init']:.3f} align "
            f"{st['scale_align']:.3f} final {st['scale']:.3f}, boxes "
            f"{st.get('terrain', {}).get('boxes')}, {dt:.1f} s"
        )
        rows.append(row)
        with open(args.out / (args.json + ".partial.jsonl"), "a") as f:  # survives an abort
            f.write(json.dumps(row, default=float) + "\n")
    if pool is not None:
        pool.close()
        pool.join()
    parts = {}
    for name in ("tune", "held", "fresh"):
        rs = [r for r in rows if r["part"] == name]
        if rs:
            parts[name] = summary(rs)
    if len(parts) > 1:
        parts["all"] = summary(rows)
    goals = {name: {g: bool(f(s)) for g, f in GOALS} for name, s in parts.items()}
    result = {
        "window": WINDOW,
        "rows": rows,
        "summary": parts,
        "goals": goals,
        "load": os.getloadavg(),
    }
    from meshmimic_envs.atomic import write_text_atomic

    write_text_atomic(args.out / args.json, json.dumps(result, indent=1, default=float))
    text = table(rows) + "\n\n" + summary_table(parts) + "\n"
    write_text_atomic(args.out / args.json.replace(".json", ".md"), text)
    print(text)
    for name, g in goals.items():
        print(name, ", ".join(f"{k}: {'met' if v else 'NOT met'}" for k, v in g.items()))
    if args.plot:
        before = json.loads(args.before.read_text())["rows"] if args.before else None
        plot(rows, args.plot, before)


if __name__ == "__main__":
    main()
