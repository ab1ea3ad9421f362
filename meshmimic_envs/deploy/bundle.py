"""The policy bundle: ``policy.onnx`` + ``metadata.json`` (+ an optional ``clip.npz``), and its
checks.

A bundle is everything the robot side needs to run a tracking policy without this package's training
or env code: the ONNX actor (observation normalisation baked in, input ``obs (N, obs_dim)`` float32,
output ``action (N, 29)`` float32), the robot constants the policy was trained with, and the
observation layout. The format is documented in ``docs/deploy.md``. :func:`load_bundle` refuses a
bundle whose metadata does not match the robot (:class:`~meshmimic_envs.errors.InvalidBundle` naming
the field).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from meshmimic_envs.atomic import atomic_dir
from meshmimic_envs.clips import Clip
from meshmimic_envs.deploy.metadata import (
    BUNDLE_SCHEMA_VERSION,
    CLIP_FILE,
    COMMAND_HZ,
    KNOWN_TERMS,
    METADATA_FILE,
    NUM_JOINTS,
    ONNX_FILE,
    READABLE_SCHEMA_VERSIONS,
    ROBOT_ID,
    STATE_ESTIMATION_TERMS,
    BundleMetadata,
    _fail,
    check_metadata,
    default_env_config,
    default_policy_terms,
    g1_metadata,
    migrate_metadata,
    policy_layout,
    term_size,
)
from meshmimic_envs.deploy.onnx_metadata import (
    ONNX_METADATA_KEYS,
    ONNX_SIDECAR_KEY,
    attach_onnx_metadata,
    check_onnx_metadata,
    onnx_metadata_props,
    parse_onnx_metadata,
)
from meshmimic_envs.errors import InvalidBundle
from meshmimic_envs.robots import g1

__all__ = [
    "attach_onnx_metadata",
    "BUNDLE_SCHEMA_VERSION",
    "BundleMetadata",
    "check_metadata",
    "check_onnx_metadata",
    "CLIP_FILE",
    "COMMAND_HZ",
    "default_env_config",
    "default_policy_terms",
    "g1_metadata",
    "KNOWN_TERMS",
    "load_bundle",
    "METADATA_FILE",
    "migrate_metadata",
    "NUM_JOINTS",
    "ONNX_FILE",
    "ONNX_METADATA_KEYS",
    "onnx_metadata_props",
    "onnx_session",
    "ONNX_SIDECAR_KEY",
    "parse_onnx_metadata",
    "policy_layout",
    "PolicyBundle",
    "READABLE_SCHEMA_VERSIONS",
    "ROBOT_ID",
    "STATE_ESTIMATION_TERMS",
    "term_size",
    "write_bundle",
]


@dataclass(frozen=True, eq=False, kw_only=True)
class PolicyBundle:
    """A loaded bundle: metadata, the onnxruntime session and (optionally) the bundled clip."""

    folder: Path
    metadata: BundleMetadata
    session: object
    """``onnxruntime.InferenceSession`` (single-threaded)."""
    clip: object | None = None
    """The bundled :class:`~meshmimic_envs.clips.Clip`, if ``clip.npz`` is present."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Raw action ``(29,)`` (float64) for one observation ``(obs_dim,)``."""
        x = np.asarray(obs, dtype=np.float32).reshape(1, -1)
        (out,) = self.session.run([self.metadata.onnx_output], {self.metadata.onnx_input: x})
        return np.asarray(out[0], dtype=np.float64)


def onnx_session(path: str | os.PathLike):
    """A single-threaded CPU onnxruntime session (the robot's control loop wants no thread pool)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])


def load_bundle(folder: str | os.PathLike) -> PolicyBundle:
    """Read and check a bundle folder.

    Raises:
        InvalidBundle: a missing file, unreadable JSON, metadata that does not match the robot
            (:func:`check_metadata`), or an ONNX graph whose input/output shapes disagree with the
            metadata.
    """
    folder = Path(folder)
    meta_path, onnx_path = folder / METADATA_FILE, folder / ONNX_FILE
    if not onnx_path.is_file():
        raise InvalidBundle(
            f"{folder}: not a policy bundle, {ONNX_FILE} is missing (needs {ONNX_FILE} and "
            f"{METADATA_FILE})"
        )
    try:
        session = onnx_session(onnx_path)
    except Exception as exc:  # onnxruntime raises its own exception types
        raise InvalidBundle(f"{onnx_path}: onnxruntime cannot load it: {exc}") from exc
    props = dict(session.get_modelmeta().custom_metadata_map)
    if meta_path.is_file():
        try:
            data = json.loads(meta_path.read_text())
        except (OSError, ValueError) as exc:
            raise InvalidBundle(f"{meta_path}: not readable JSON: {exc}") from exc
    elif ONNX_SIDECAR_KEY in props:  # an ONNX file that carries its own metadata
        try:
            data = json.loads(props[ONNX_SIDECAR_KEY])
        except ValueError as exc:
            raise InvalidBundle(f"{onnx_path}: metadata_props {ONNX_SIDECAR_KEY!r}: {exc}") from exc
        meta_path = onnx_path
    else:
        raise InvalidBundle(
            f"{folder}: not a policy bundle, {METADATA_FILE} is missing and {ONNX_FILE} has no "
            f"{ONNX_SIDECAR_KEY!r} metadata_props"
        )
    meta = BundleMetadata.from_json(data, str(meta_path))
    check_metadata(meta, where=str(meta_path))
    inputs, outputs = session.get_inputs(), session.get_outputs()
    in_names, out_names = [i.name for i in inputs], [o.name for o in outputs]
    if meta.onnx_input not in in_names:
        raise _fail(
            str(meta_path),
            "onnx_input",
            f"is {meta.onnx_input!r}, the graph's inputs are {in_names}",
        )
    if meta.onnx_output not in out_names:
        raise _fail(
            str(meta_path),
            "onnx_output",
            f"is {meta.onnx_output!r}, the graph's outputs are {out_names}",
        )
    in_dim = inputs[in_names.index(meta.onnx_input)].shape[-1]
    out_dim = outputs[out_names.index(meta.onnx_output)].shape[-1]
    if isinstance(in_dim, int) and in_dim != meta.observation_dim:
        raise _fail(
            str(meta_path),
            "observation_dim",
            f"is {meta.observation_dim}, the ONNX input takes {in_dim}",
        )
    if isinstance(out_dim, int) and out_dim != NUM_JOINTS:
        raise InvalidBundle(
            f"{onnx_path}: output has {out_dim} values, the robot has {NUM_JOINTS} joints"
        )
    check_onnx_metadata(props, meta, str(onnx_path))
    clip = None
    if (folder / CLIP_FILE).is_file():
        clip = Clip.load(folder / CLIP_FILE)
        if tuple(clip.joint_names) != g1.JOINT_NAMES:
            raise InvalidBundle(f"{folder / CLIP_FILE}: joint_names differ from the robot's")
    return PolicyBundle(folder=folder, metadata=meta, session=session, clip=clip)


def write_bundle(
    folder: str | os.PathLike, onnx_bytes: bytes, metadata: BundleMetadata, clip=None
) -> Path:
    """Write a bundle folder atomically (:func:`meshmimic_envs.atomic.atomic_dir`; an old bundle is
    replaced as a whole); the ONNX file gets :func:`onnx_metadata_props`."""
    folder = Path(folder)
    check_metadata(metadata, where=str(folder / METADATA_FILE))
    with atomic_dir(folder) as tmp:
        (tmp / ONNX_FILE).write_bytes(attach_onnx_metadata(onnx_bytes, metadata))
        (tmp / METADATA_FILE).write_text(json.dumps(metadata.to_json(), indent=2) + "\n")
        if clip is not None:
            clip.save(tmp / CLIP_FILE)
    return folder
