"""The ONNX file's own ``metadata_props``: a bundle's metadata in the keys and formats mjlab's and
BeyondMimic's tools read, plus the whole ``metadata.json`` as a sidecar; written on export, checked
against ``metadata.json`` on load."""

from __future__ import annotations

import json

import numpy as np

from meshmimic_envs.deploy.metadata import BundleMetadata
from meshmimic_envs.errors import InvalidBundle
from meshmimic_envs.robots import g1

ONNX_METADATA_KEYS: tuple[str, ...] = (
    "joint_names",
    "joint_stiffness",
    "joint_damping",
    "default_joint_pos",
    "action_scale",
    "anchor_body_name",
    "body_names",
    "observation_names",
)
"""The keys of the ONNX file's own ``metadata_props`` that mjlab's and BeyondMimic's tools read
(comma-separated strings, joint arrays in ``joint_names`` order)."""


ONNX_SIDECAR_KEY = "meshmimic_metadata"
"""The ONNX ``metadata_props`` key that holds the whole ``metadata.json`` (as JSON)."""


def _csv(values) -> str:
    # repr of a float64 round-trips exactly (mjlab writes 3 decimals; more is still parseable)
    return ",".join(repr(float(v)) for v in values)


def onnx_metadata_props(meta: BundleMetadata) -> dict[str, str]:
    """The ONNX ``metadata_props`` of a bundle: :data:`ONNX_METADATA_KEYS` in mjlab's formats
    (``joint_stiffness`` = kp, ``joint_damping`` = kd, ``body_names`` the tracked bodies,
    ``observation_names`` the policy terms in order), ``run_path`` (the source) and
    :data:`ONNX_SIDECAR_KEY`."""
    env = meta.env_config or {}
    bodies = env.get("tracked_bodies") or list(g1.TRACKED_BODIES)
    return {
        "joint_names": ",".join(meta.joint_names),
        "joint_stiffness": _csv(meta.kp),
        "joint_damping": _csv(meta.kd),
        "default_joint_pos": _csv(meta.default_joint_pos),
        "action_scale": _csv(meta.action_scale),
        "anchor_body_name": meta.anchor_body,
        "body_names": ",".join(bodies),
        "observation_names": ",".join(meta.observation_terms),
        "run_path": meta.source,
        ONNX_SIDECAR_KEY: json.dumps(meta.to_json(), separators=(",", ":")),
    }


def attach_onnx_metadata(onnx_bytes: bytes, meta: BundleMetadata) -> bytes:
    """``onnx_bytes`` with :func:`onnx_metadata_props` in its ``metadata_props`` (earlier values of
    those keys replaced; the graph, and so every weight, unchanged)."""
    import onnx

    model = onnx.load_from_string(onnx_bytes)
    props = onnx_metadata_props(meta)
    kept = [(p.key, p.value) for p in model.metadata_props if p.key not in props]
    del model.metadata_props[:]
    for key, value in [*kept, *props.items()]:
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    return model.SerializeToString()


def parse_onnx_metadata(props: dict[str, str]) -> dict[str, list | str]:
    """The :data:`ONNX_METADATA_KEYS` of ``props`` parsed: name lists split at commas, joint arrays
    as float lists (keys that are absent are left out)."""
    out: dict[str, list | str] = {}
    for key in ONNX_METADATA_KEYS:
        if key not in props:
            continue
        value = props[key]
        if key == "anchor_body_name":
            out[key] = value
        elif key in ("joint_names", "body_names", "observation_names"):
            out[key] = [v for v in value.split(",") if v]
        else:
            out[key] = [float(v) for v in value.split(",") if v]
    return out


def check_onnx_metadata(props: dict[str, str], meta: BundleMetadata, where: str) -> None:
    """Refuse ONNX ``metadata_props`` that disagree with the sidecar metadata (a bundle whose two
    copies were edited apart); a file without them (schema 1) passes."""
    try:
        parsed = parse_onnx_metadata(props)
    except ValueError as exc:
        raise InvalidBundle(
            f"{where}: ONNX metadata_props are not comma-separated numbers: {exc}"
        ) from None
    expected = {
        "joint_names": list(meta.joint_names),
        "joint_stiffness": meta.array("kp"),
        "joint_damping": meta.array("kd"),
        "default_joint_pos": meta.array("default_joint_pos"),
        "action_scale": meta.array("action_scale"),
        "anchor_body_name": meta.anchor_body,
        "observation_names": list(meta.observation_terms),
    }
    for key, want in expected.items():
        if key not in parsed:
            continue
        got = parsed[key]
        if isinstance(want, np.ndarray):
            same = len(got) == len(want) and np.allclose(got, want, rtol=1e-6, atol=1e-9)
        else:
            same = got == want
        if not same:
            raise InvalidBundle(
                f"{where}: ONNX metadata_props {key!r} is {props[key]!r}, metadata.json has "
                f"{want if not isinstance(want, np.ndarray) else want.tolist()}"
            )
