"""An ONNX policy exported by mjlab's tracking runner as one of our policy bundles, so that
``meshmimic deploy --backend sim2sim`` runs it.

mjlab's ``MotionTrackingOnPolicyRunner`` exports ``obs (1, D)`` and ``time_step (1, 1)`` to
``actions (1, 29)`` plus the motion's reference at that step, with comma-separated
``metadata_props`` (``joint_names``, ``joint_stiffness``, ``joint_damping``, ``default_joint_pos``,
``action_scale``, ``observation_names``, ``anchor_body_name``, ...; 3 decimals). Its actor
observation is ours under other names, with one reference frame (no history, no future)::

    mjlab actor term      our policy term(s)                  size
    command               ref_joint_pos, ref_joint_vel        29 + 29
    motion_anchor_pos_b   ref_anchor_pos_b                    3
    motion_anchor_ori_b   ref_anchor_ori_b                    6
    base_lin_vel          base_lin_vel_b                      3
    base_ang_vel          base_ang_vel_b                      3
    joint_pos             joint_pos_rel                       29
    joint_vel             joint_vel                           29
    actions               last_action                         29

so the translation is the bundle's layout (``history_steps = future_steps = 0``, the terms in
mjlab's order) and the graph cut down to ``obs -> actions`` (``onnx.utils.Extractor``; the motion
outputs and ``time_step`` are not needed: the controller holds the reference). Joint order and the
action's ``q* = q0 + scale * a`` are mjlab's and ours alike; the gains, default pose and scales in
mjlab's metadata are rounded to 3 decimals, so where they agree with the G1 constants to that
rounding the bundle carries the exact constants (else mjlab's values). Two sensor differences are
left: mjlab's ``base_lin_vel``/``base_ang_vel`` are read at the pelvis IMU site, ours at the pelvis
frame (the IMU's offset from the pelvis origin is a few centimetres).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from meshmimic_envs.deploy.bundle import (
    BundleMetadata,
    check_metadata,
    load_bundle,
    policy_layout,
    write_bundle,
)
from meshmimic_envs.errors import InvalidBundle
from meshmimic_envs.robots import g1

MJLAB_TO_OURS: dict[str, tuple[str, ...]] = {
    "command": ("ref_joint_pos", "ref_joint_vel"),
    "motion_anchor_pos_b": ("ref_anchor_pos_b",),
    "motion_anchor_ori_b": ("ref_anchor_ori_b",),
    "base_lin_vel": ("base_lin_vel_b",),
    "base_ang_vel": ("base_ang_vel_b",),
    "joint_pos": ("joint_pos_rel",),
    "joint_vel": ("joint_vel",),
    "actions": ("last_action",),
}
"""mjlab's tracking actor terms and the policy terms of ours that hold the same values."""
ROUNDING = 5.1e-4
"""mjlab writes its metadata with 3 decimals: values that agree to this are the same constant."""


def _csv(props: dict, key: str, where: str) -> list[str]:
    if key not in props:
        raise InvalidBundle(f"{where}: ONNX metadata_props lacks {key!r} (has {sorted(props)})")
    return [s for s in props[key].split(",") if s != ""]


def _floats(props: dict, key: str, where: str) -> np.ndarray:
    try:
        values = np.array([float(s) for s in _csv(props, key, where)])
    except ValueError as exc:
        raise InvalidBundle(f"{where}: metadata {key!r} is not numbers: {exc}") from exc
    if values.shape != (len(g1.JOINT_NAMES),):
        raise InvalidBundle(f"{where}: metadata {key!r} has {values.size} values, expected 29")
    return values


def _exact(values: np.ndarray, constant: np.ndarray) -> tuple[np.ndarray, bool]:
    """``constant`` where ``values`` is it to mjlab's rounding, else ``values``."""
    same = bool(np.all(np.abs(values - constant) <= ROUNDING * np.maximum(1.0, np.abs(constant))))
    return (constant.copy() if same else values), same


def read_mjlab_onnx(path: str | os.PathLike) -> dict:
    """The metadata of an mjlab tracking ONNX: ``{"props", "inputs", "outputs", "obs_dim"}``.

    Raises:
        InvalidBundle: not loadable, or not mjlab's tracking export (inputs ``obs``, ``time_step``;
            output ``actions``).
    """
    import onnx

    path = Path(path)
    try:
        model = onnx.load(str(path))
    except Exception as exc:  # onnx raises its own types
        raise InvalidBundle(f"{path}: not a readable ONNX model: {exc}") from exc
    props = {p.key: p.value for p in model.metadata_props}
    inputs = [i.name for i in model.graph.input]
    outputs = [o.name for o in model.graph.output]
    if "obs" not in inputs or "actions" not in outputs:
        raise InvalidBundle(
            f"{path}: not an mjlab tracking policy (inputs {inputs}, outputs {outputs}; expected "
            "input 'obs' and output 'actions')"
        )
    dims = model.graph.input[inputs.index("obs")].type.tensor_type.shape.dim
    return {
        "model": model,
        "props": props,
        "inputs": inputs,
        "outputs": outputs,
        "obs_dim": int(dims[-1].dim_value),
    }


def mjlab_metadata(
    props: dict, obs_dim: int, *, clip_id: str = "", source: str = "", where: str = "mjlab ONNX"
) -> BundleMetadata:
    """Our bundle metadata for an mjlab tracking policy with ONNX ``metadata_props`` ``props``.

    Raises:
        InvalidBundle: another robot's joints or order, an actor term we cannot build, observation
            history, scales or clips (mjlab's defaults have none), or a width that is not the sum.
    """
    joints = _csv(props, "joint_names", where)
    if tuple(joints) != g1.JOINT_NAMES:
        raise InvalidBundle(
            f"{where}: joint_names are not the G1's in model order: {joints[:4]}...; expected "
            f"{list(g1.JOINT_NAMES[:4])}..."
        )
    names = _csv(props, "observation_names", where)
    unknown = [n for n in names if n not in MJLAB_TO_OURS]
    if unknown:
        raise InvalidBundle(
            f"{where}: actor observation term(s) {unknown} have no deploy equivalent; supported: "
            f"{sorted(MJLAB_TO_OURS)}"
        )
    for key, neutral in (
        ("observation_terms_history_length", {"0", "0.000", "1", "1.000"}),
        ("observation_terms_scale", {"1.0", "1.000", "1"}),
        ("observation_terms_clip", {"-inf;inf"}),
    ):
        if key in props:
            values = props[key].split(",")
            odd = [(n, v) for n, v in zip(names, values, strict=False) if v not in neutral]
            if odd:
                raise InvalidBundle(f"{where}: {key} {odd} is not supported by the deploy side")
    terms = tuple(t for n in names for t in MJLAB_TO_OURS[n])
    layout = policy_layout(terms, 0, 0)
    dim = max(stop for _, stop in layout.values())
    if dim != obs_dim:
        raise InvalidBundle(
            f"{where}: the terms {names} add up to {dim}, the ONNX obs is {obs_dim}"
        )
    kp, kp_exact = _exact(_floats(props, "joint_stiffness", where), g1.KP)
    kd, kd_exact = _exact(_floats(props, "joint_damping", where), g1.KD)
    q0, q0_exact = _exact(_floats(props, "default_joint_pos", where), g1.DEFAULT_JOINT_POS)
    scale, scale_exact = _exact(_floats(props, "action_scale", where), g1.ACTION_SCALE)
    anchor = props.get("anchor_body_name", g1.ANCHOR_BODY)
    meta = BundleMetadata(
        joint_names=list(g1.JOINT_NAMES),
        kp=kp.tolist(),
        kd=kd.tolist(),
        default_joint_pos=q0.tolist(),
        action_scale=scale.tolist(),
        observation_terms=layout,
        observation_dim=dim,
        history_steps=0,
        future_steps=0,
        anchor_body=anchor,
        clip_id=clip_id,
        control_hz=50.0,
        action_limit=None,  # mjlab's tracking runner does not clip actions (clip_actions None)
        normalization={"baked": True, "by": "rsl_rl (mjlab export)"},
        source=source,
        export_check={
            "g1_constants": {
                "kp": kp_exact,
                "kd": kd_exact,
                "default_joint_pos": q0_exact,
                "action_scale": scale_exact,
            }
        },
    )
    check_metadata(meta, where=where)
    return meta


def bundle_from_mjlab(
    onnx_path: str | os.PathLike,
    out: str | os.PathLike,
    *,
    clip_id: str = "",
    clip=None,
    samples: int = 64,
    seed: int = 0,
) -> Path:
    """Write a policy bundle (``policy.onnx`` + ``metadata.json`` [+ ``clip.npz``]) from mjlab's
    tracking ONNX at ``onnx_path``; returns ``out``.

    The bundle's graph is mjlab's cut to ``obs -> action``; ``export_check`` records its largest
    difference from mjlab's full graph (``time_step`` 0) on ``samples`` random observations.

    Raises:
        InvalidBundle: see :func:`read_mjlab_onnx` and :func:`mjlab_metadata`.
    """
    import onnx
    import onnx.utils
    import onnxruntime as ort

    onnx_path = Path(onnx_path)
    info = read_mjlab_onnx(onnx_path)
    meta = mjlab_metadata(
        info["props"], info["obs_dim"], clip_id=clip_id, source=str(onnx_path), where=str(onnx_path)
    )
    model = onnx.utils.Extractor(info["model"]).extract_model(["obs"], ["actions"])
    model.graph.output[0].name = "action"
    for node in model.graph.node:
        node.output[:] = ["action" if o == "actions" else o for o in node.output]
    model.metadata_props.extend(info["model"].metadata_props)
    onnx.checker.check_model(model)
    data = model.SerializeToString()

    rng = np.random.default_rng(seed)
    full = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    cut = ort.InferenceSession(data, providers=["CPUExecutionProvider"])
    worst = 0.0
    for _ in range(samples):
        obs = rng.normal(size=(1, meta.observation_dim)).astype(np.float32)
        feeds = {"obs": obs}
        if "time_step" in info["inputs"]:
            feeds["time_step"] = np.zeros((1, 1), np.float32)
        (a_full,) = full.run(["actions"], feeds)
        (a_cut,) = cut.run(["action"], {"obs": obs})
        worst = max(worst, float(np.max(np.abs(a_full - a_cut))))
    meta.export_check = {**meta.export_check, "max_abs_diff": worst, "samples": samples}
    return write_bundle(out, data, meta, clip=clip)


def check_pairs(bundle_dir: str | os.PathLike, pairs: str | os.PathLike) -> dict:
    """The bundle's actions against the torch policy's on mjlab's own observations (``pairs.npz``
    with ``obs (N, D)`` and ``actions (N, 29)`` from ``python -m meshmimic_mjlab.play``)."""

    b = load_bundle(bundle_dir)
    with np.load(pairs) as z:
        obs, act = z["obs"], z["actions"]
    got = np.stack([b.act(o) for o in obs])
    return {"pairs": int(len(obs)), "max_abs_diff": float(np.max(np.abs(got - act)))}


def main(argv: list[str] | None = None) -> int:
    import argparse
    import json

    p = argparse.ArgumentParser(
        prog="python -m meshmimic_envs.deploy.mjlab_policy",
        description="bundle an mjlab tracking ONNX for `meshmimic deploy`",
    )
    p.add_argument("onnx", help="the .onnx mjlab's tracking runner wrote")
    p.add_argument("--out", required=True, help="bundle folder to write")
    p.add_argument("--clip-id", default="", help="scene the policy tracks (e.g. CB2)")
    p.add_argument("--pairs", default=None, help="pairs.npz to check the bundle against")
    args = p.parse_args(argv)
    out = bundle_from_mjlab(args.onnx, args.out, clip_id=args.clip_id)
    meta = json.loads((Path(out) / "metadata.json").read_text())
    result = {"bundle": str(out), "export_check": meta["export_check"]}
    if args.pairs:
        result["torch_vs_bundle"] = check_pairs(out, args.pairs)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
