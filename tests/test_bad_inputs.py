"""Every subcommand against malformed files, out-of-range numbers and hostile names.

Each case runs ``meshmimic_envs.cli.main(argv)`` in-process and asserts the contract of
docs/reliability.md: exit code 2, exactly one line on stderr (``meshmimic <command>: error: ...``),
no traceback, and nothing left in the output folder (no partial file, no hidden temp folder).
The few checks that need a real process (a kill mid-write, concurrent writers, SIGINT) live in
tests/test_faults_processes.py.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import zipfile
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from meshmimic_envs import cli

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "datasets" / "CB2"

# ---------------------------------------------------------------------------------------------
# bad files, made once per session


def _clip_arrays(frames: int = 30) -> dict:
    with np.load(SCENE / "clip.npz", allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    for k in (
        "joint_pos",
        "joint_vel",
        "body_pos_w",
        "body_quat_w",
        "body_lin_vel_w",
        "body_ang_vel_w",
        "contacts",
    ):
        data[k] = data[k][:frames]
    return data


def _write_npz(path: Path, data: dict) -> Path:
    np.savez(path, **data)
    return path


def _common_bad(root: Path, suffix: str, prefix: str) -> dict[str, Path]:
    """Bad files any loader must refuse: empty, random bytes, text, a folder, missing."""
    rng = np.random.default_rng(0)
    root = root / prefix
    root.mkdir()
    out = {}
    out["empty"] = root / f"empty{suffix}"
    out["empty"].write_bytes(b"")
    out["random"] = root / f"random{suffix}"
    out["random"].write_bytes(rng.bytes(4096))
    out["text"] = root / f"text{suffix}"
    out["text"].write_text("hello, this is not that kind of file\n")
    out["folder"] = root / f"folder{suffix}"
    out["folder"].mkdir()
    out["missing"] = root / f"missing{suffix}"
    out["nul"] = root / f"nul{suffix}"
    out["nul"].write_bytes(b"\0" * 1000)
    return out


@pytest.fixture(scope="session")
def bad(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("bad_inputs")
    files: dict[str, Path] = {}
    # --- clips (.npz)
    good = _clip_arrays()
    files["clip_good"] = _write_npz(root / "good_clip.npz", good)
    for k, v in _common_bad(root, ".npz", "clip").items():
        files[f"clip_{k}"] = v
    raw = (root / "good_clip.npz").read_bytes()
    files["clip_truncated"] = root / "truncated.npz"
    files["clip_truncated"].write_bytes(raw[: len(raw) // 2])
    files["clip_zip_of_text"] = root / "zip_of_text.npz"
    with zipfile.ZipFile(files["clip_zip_of_text"], "w") as zf:
        zf.writestr("joint_pos.npy", "not an array")

    def variant(name: str, **changes) -> None:
        data = dict(good)
        for key, value in changes.items():
            if value is None:
                data.pop(key)
            else:
                data[key] = value
        files[f"clip_{name}"] = _write_npz(root / f"clip_{name}.npz", data)

    jp = good["joint_pos"]
    variant("nan_joint", joint_pos=np.where(np.arange(jp.size).reshape(jp.shape) == 5, np.nan, jp))
    variant("inf_vel", joint_vel=np.full_like(good["joint_vel"], np.inf))
    variant("huge_joint", joint_pos=np.full_like(jp, 1e6))
    variant("far_joint", joint_pos=jp + 3.0)
    variant(
        "one_frame",
        **{
            k: good[k][:1]
            for k in (
                "joint_pos",
                "joint_vel",
                "body_pos_w",
                "body_quat_w",
                "body_lin_vel_w",
                "body_ang_vel_w",
                "contacts",
            )
        },
    )
    variant(
        "zero_frames",
        **{
            k: good[k][:0]
            for k in (
                "joint_pos",
                "joint_vel",
                "body_pos_w",
                "body_quat_w",
                "body_lin_vel_w",
                "body_ang_vel_w",
                "contacts",
            )
        },
    )
    variant("wrong_shape", joint_pos=jp[:, :28])
    variant("wrong_rank", body_pos_w=good["body_pos_w"][:, :, :2])
    variant("transposed", joint_pos=jp.T.copy())
    variant("missing_field", joint_vel=None)
    variant("missing_fps", fps=None)
    variant("zero_fps", fps=np.float64(0.0))
    variant("neg_fps", fps=np.float64(-50.0))
    variant("nan_fps", fps=np.float64(np.nan))
    variant("inf_fps", fps=np.float64(np.inf))
    variant("huge_fps", fps=np.float64(1e12))
    variant("text_fps", fps=np.array("fifty"))
    variant("array_fps", fps=np.array([50.0, 60.0]))
    variant("zero_quat", body_quat_w=np.zeros_like(good["body_quat_w"]))
    variant("nonunit_quat", body_quat_w=good["body_quat_w"] * 2.0)
    variant("future_schema", schema_version=np.int64(99))
    variant("dup_names", joint_names=np.array([good["joint_names"][0]] * 29))
    variant("short_names", joint_names=good["joint_names"][:28])
    variant("object_array", joint_pos=np.array([None] * 10, dtype=object))
    variant("string_joint", joint_pos=np.array([["a"] * 29] * 30))
    variant("complex_joint", joint_pos=jp.astype(np.complex128) + 1j)
    variant("wrong_contacts", contacts=good["contacts"][:, :2])
    variant("wrong_joint_names", joint_names=np.array([f"j{i}" for i in range(29)]))
    # --- mjlab motions
    mj = {
        "fps": np.array([50.0]),
        "joint_pos": good["joint_pos"].astype(np.float32),
        "joint_vel": good["joint_vel"].astype(np.float32),
        "body_pos_w": good["body_pos_w"].astype(np.float32),
        "body_quat_w": good["body_quat_w"].astype(np.float32),
        "body_lin_vel_w": good["body_lin_vel_w"].astype(np.float32),
        "body_ang_vel_w": good["body_ang_vel_w"].astype(np.float32),
    }

    def mj_variant(name: str, **changes) -> None:
        data = dict(mj)
        for key, value in changes.items():
            if value is None:
                data.pop(key)
            else:
                data[key] = value
        files[f"mj_{name}"] = _write_npz(root / f"mj_{name}.npz", data)

    mj_variant("nan", joint_pos=np.full_like(mj["joint_pos"], np.nan))
    mj_variant("missing", body_quat_w=None)
    mj_variant("shape", joint_pos=mj["joint_pos"][:, :10])
    mj_variant("zero_fps", fps=np.array([0.0]))
    mj_variant("nan_fps", fps=np.array([np.nan]))
    mj_variant("one_frame", **{k: mj[k][:1] for k in mj if k != "fps"})
    mj_variant("huge_joint", joint_pos=np.full_like(mj["joint_pos"], 1e6))
    mj_variant("empty_fps", fps=np.zeros(0))
    mj_variant("text_fps", fps=np.array(["x"]))
    # --- point clouds
    for k, v in _common_bad(root, ".npy", "pts").items():
        files[f"pts_{k}"] = v
    np.save(root / "pts_2col.npy", np.zeros((100, 2)))
    files["pts_2col"] = root / "pts_2col.npy"
    np.save(root / "pts_nan.npy", np.full((200, 3), np.nan))
    files["pts_nan"] = root / "pts_nan.npy"
    np.save(root / "pts_inf.npy", np.where(np.eye(200, 3) > 0, np.inf, 1.0))
    files["pts_inf"] = root / "pts_inf.npy"
    np.save(root / "pts_zero.npy", np.zeros((0, 3)))
    files["pts_zero"] = root / "pts_zero.npy"
    np.save(root / "pts_1d.npy", np.zeros(30))
    files["pts_1d"] = root / "pts_1d.npy"
    np.save(root / "pts_3d.npy", np.zeros((10, 10, 3)))
    files["pts_3d"] = root / "pts_3d.npy"
    np.save(root / "pts_str.npy", np.array([["a", "b", "c"]] * 10))
    files["pts_str"] = root / "pts_str.npy"
    np.save(root / "pts_single.npy", np.zeros((1, 3)))
    files["pts_single"] = root / "pts_single.npy"
    np.save(root / "pts_huge.npy", np.full((100, 3), 1e300))
    files["pts_huge"] = root / "pts_huge.npy"
    files["pts_xyz_text"] = root / "garbage.xyz"
    files["pts_xyz_text"].write_text("x y z\na b c\n")
    files["pts_xyz_nan"] = root / "nan.xyz"
    files["pts_xyz_nan"].write_text("nan nan nan\n" * 50)
    files["pts_csv_ragged"] = root / "ragged.csv"
    files["pts_csv_ragged"].write_text("1,2,3\n4,5\n")
    files["pts_ply_random"] = root / "random.ply"
    files["pts_ply_random"].write_bytes(np.random.default_rng(1).bytes(2000))
    files["pts_unknown_ext"] = root / "cloud.las"
    files["pts_unknown_ext"].write_text("1 2 3\n")
    # --- terrains
    for k, v in _common_bad(root, ".obj", "obj").items():
        files[f"obj_{k}"] = v
    files["obj_nan"] = root / "nan.obj"
    files["obj_nan"].write_text(
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv nan 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
    )
    files["obj_flat"] = root / "flat.obj"
    files["obj_flat"].write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    files["obj_bad_index"] = root / "bad_index.obj"
    files["obj_bad_index"].write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99\n")
    files["obj_huge"] = root / "huge.obj"
    files["obj_huge"].write_text(
        "v 0 0 0\nv 1e300 0 0\nv 0 1e300 0\nv 0 0 1e300\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
    )
    files["stl_random"] = root / "random.stl"
    files["stl_random"].write_bytes(np.random.default_rng(2).bytes(3000))
    files["ply_text"] = root / "text.ply"
    files["ply_text"].write_text("ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
    files["terrain_bin"] = root / "random.bin"
    files["terrain_bin"].write_bytes(np.random.default_rng(3).bytes(3000))
    files["json_binary"] = root / "binary.json"
    files["json_binary"].write_bytes(np.random.default_rng(4).bytes(500))
    files["json_list"] = root / "list.json"
    files["json_list"].write_text("[1, 2, 3]\n")
    files["json_empty"] = root / "empty.json"
    files["json_empty"].write_text("")
    files["json_null"] = root / "null.json"
    files["json_null"].write_text("null")
    files["json_string"] = root / "string.json"
    files["json_string"].write_text('"terrain"')
    files["json_nan_box"] = root / "nan_box.json"
    files["json_nan_box"].write_text(
        json.dumps(
            {"name": "x", "boxes": [{"center": [0, 0, "NaN"], "half_extents": [1, 1, 1], "yaw": 0}]}
        ).replace('"NaN"', "NaN")
    )
    files["json_neg_box"] = root / "neg_box.json"
    files["json_neg_box"].write_text(
        json.dumps(
            {"name": "x", "boxes": [{"center": [0, 0, 0], "half_extents": [-1, 1, 1], "yaw": 0}]}
        )
    )
    files["json_bad_box"] = root / "bad_box.json"
    files["json_bad_box"].write_text(json.dumps({"name": "x", "boxes": [{"center": "abc"}]}))
    files["json_boxes_not_list"] = root / "boxes_str.json"
    files["json_boxes_not_list"].write_text(json.dumps({"name": "x", "boxes": "abc"}))
    files["json_utf16"] = root / "utf16.json"
    files["json_utf16"].write_bytes('{"name": "x"}'.encode("utf-16"))
    files["terrain_dir_empty"] = root / "terrain_empty_dir"
    files["terrain_dir_empty"].mkdir()
    # --- human motions
    for k, v in _common_bad(root, ".npy", "mocap").items():
        files[f"mocap_{k}"] = v
    for k, v in _common_bad(root, ".npz", "motion").items():
        files[f"motion_{k}"] = v
    np.save(root / "mocap_shape.npy", np.zeros((10, 52, 3)))
    files["mocap_shape"] = root / "mocap_shape.npy"
    np.save(root / "mocap_nan.npy", np.full((20, 53, 3), np.nan))
    files["mocap_nan"] = root / "mocap_nan.npy"
    np.save(root / "mocap_zero.npy", np.zeros((0, 53, 3)))
    files["mocap_zero"] = root / "mocap_zero.npy"
    files["motion_clip"] = files["clip_good"]  # a clip is not a human motion
    files["bvh_random"] = root / "random.bvh"
    files["bvh_random"].write_bytes(np.random.default_rng(5).bytes(800))
    files["bvh_empty"] = root / "empty.bvh"
    files["bvh_empty"].write_text("")
    files["bvh_header_only"] = root / "header.bvh"
    files["bvh_header_only"].write_text("HIERARCHY\nROOT Hips\n{\n")
    # --- policies
    for k, v in _common_bad(root, ".onnx", "onnx").items():
        files[f"onnx_{k}"] = v
    for k, v in _common_bad(root, ".zip", "zip").items():
        files[f"zip_{k}"] = v
    files["zip_of_text"] = root / "model_text.zip"
    with zipfile.ZipFile(files["zip_of_text"], "w") as zf:
        zf.writestr("data", "not json")
    files["policy_txt"] = root / "policy.txt"
    files["policy_txt"].write_text("x")
    # --- bundles
    files["bundle_empty"] = root / "bundle_empty"
    files["bundle_empty"].mkdir()
    files["bundle_kp_abc"] = _bundle(root / "bundle_kp_abc", {"kp": "abc"})
    files["bundle_kp_short"] = _bundle(root / "bundle_kp_short", {"kp": [1.0, 2.0]})
    files["bundle_kp_nan"] = _bundle(root / "bundle_kp_nan", {"kp": [float("nan")] * 29})
    files["bundle_hz_zero"] = _bundle(root / "bundle_hz_zero", {"control_hz": 0})
    files["bundle_hz_str"] = _bundle(root / "bundle_hz_str", {"control_hz": "fast"})
    files["bundle_meta_list"] = _bundle(root / "bundle_meta_list", None)
    files["bundle_meta_random"] = _bundle(root / "bundle_meta_random", b"\x00\xff\x10garbage")
    # --- capture bundles and run dirs
    files["capture_empty"] = root / "capture_empty"
    files["capture_empty"].mkdir()
    files["capture_random"] = root / "capture_random"
    files["capture_random"].mkdir()
    (files["capture_random"] / "bundle.json").write_bytes(b"\x00\x01garbage")
    (files["capture_random"] / "frames.npz").write_bytes(b"garbage")
    files["capture_bad_header"] = root / "capture_bad_header"
    files["capture_bad_header"].mkdir()
    (files["capture_bad_header"] / "bundle.json").write_text(json.dumps({"schema_version": 1}))
    (files["capture_bad_header"] / "frames.npz").write_bytes(b"")
    files["run_empty"] = root / "run_empty"
    files["run_empty"].mkdir()
    files["run_bad_config"] = root / "run_bad_config"
    files["run_bad_config"].mkdir()
    (files["run_bad_config"] / "config.json").write_bytes(b"\xff\xfe garbage")
    (files["run_bad_config"] / "model.zip").write_bytes(b"garbage")
    files["run_config_list"] = root / "run_config_list"
    files["run_config_list"].mkdir()
    (files["run_config_list"] / "config.json").write_text("[]")
    files["run_config_nofield"] = root / "run_config_nofield"
    files["run_config_nofield"].mkdir()
    (files["run_config_nofield"] / "config.json").write_text(json.dumps({"train": {"nope": 1}}))
    files["run_random_model"] = root / "run_random_model"
    files["run_random_model"].mkdir()
    (files["run_random_model"] / "model.zip").write_bytes(np.random.default_rng(6).bytes(999))
    # --- LeRobot datasets
    files["ds_empty"] = root / "ds_empty"
    files["ds_empty"].mkdir()
    files["ds_random_info"] = root / "ds_random_info"
    (files["ds_random_info"] / "meta").mkdir(parents=True)
    (files["ds_random_info"] / "meta" / "info.json").write_bytes(b"\x00garbage")
    files["ds_info_list"] = root / "ds_info_list"
    (files["ds_info_list"] / "meta").mkdir(parents=True)
    (files["ds_info_list"] / "meta" / "info.json").write_text("[]")
    files["ds_info_nofeatures"] = root / "ds_info_nofeatures"
    (files["ds_info_nofeatures"] / "meta").mkdir(parents=True)
    (files["ds_info_nofeatures"] / "meta" / "info.json").write_text(
        json.dumps({"codebase_version": "v3.0", "fps": 50})
    )
    files["ds_not_dataset"] = root / "ds_not_dataset"
    files["ds_not_dataset"].mkdir()
    (files["ds_not_dataset"] / "keep.txt").write_text("my thesis")
    files["a_file"] = root / "a_file.txt"
    files["a_file"].write_text("I am a file\n")
    _dataset_variants(root, files)
    files["fifo"] = root / "fifo.npz"
    os.mkfifo(files["fifo"])
    files["long_name"] = root / ("x" * 300 + ".npz")  # longer than a file name may be
    return files


def _dataset_variants(root: Path, files: dict) -> None:
    """Broken copies of a real one-episode LeRobot dataset."""
    from meshmimic_envs.clips.clip import Clip
    from meshmimic_envs.export.clip_dataset import export_clip

    good = export_clip(Clip.load(files["clip_good"]), root / "ds_good")

    def variant(name: str, edit) -> None:
        folder = root / f"ds_{name}"
        shutil.copytree(good, folder)
        edit(folder)
        files[f"ds_{name}"] = folder

    def truncate(rel: str):
        def edit(folder: Path) -> None:
            data = (folder / rel).read_bytes()
            (folder / rel).write_bytes(data[: len(data) // 2])

        return edit

    def replace_json(rel: str, change: dict):
        def edit(folder: Path) -> None:
            info = json.loads((folder / rel).read_text())
            info.update(change)
            (folder / rel).write_text(json.dumps(info))

        return edit

    variant("trunc_data", truncate("data/chunk-000/file-000.parquet"))
    variant("trunc_episodes", truncate("meta/episodes/chunk-000/file-000.parquet"))
    variant("trunc_tasks", truncate("meta/tasks.parquet"))
    variant("no_tasks", lambda f: (f / "meta/tasks.parquet").unlink())
    variant("no_data", lambda f: shutil.rmtree(f / "data"))
    variant(
        "random_data",
        lambda f: (f / "data/chunk-000/file-000.parquet").write_bytes(
            np.random.default_rng(9).bytes(999)
        ),
    )
    variant("wrong_totals", replace_json("meta/info.json", {"total_episodes": 7}))
    variant("wrong_version", replace_json("meta/info.json", {"codebase_version": "v9"}))
    variant("wrong_fps", replace_json("meta/info.json", {"fps": 30}))
    variant("features_list", replace_json("meta/info.json", {"features": [1, 2]}))
    variant("fps_str", replace_json("meta/info.json", {"fps": "fast"}))


def _bundle(folder: Path, change) -> Path:
    """A bundle folder whose metadata.json is the committed Walk1 bundle's with ``change``."""
    folder.mkdir()
    src = REPO / "assets" / "policies"
    found = sorted(src.glob("**/metadata.json")) if src.is_dir() else []
    meta = json.loads(found[0].read_text()) if found else {}
    if found:
        shutil.copy(found[0].parent / "policy.onnx", folder / "policy.onnx")
    else:
        (folder / "policy.onnx").write_bytes(b"garbage")
    if isinstance(change, dict):
        meta.update(change)
        (folder / "metadata.json").write_text(json.dumps(meta))
    elif change is None:
        (folder / "metadata.json").write_text("[]")
    else:
        (folder / "metadata.json").write_bytes(change)
    return folder


# ---------------------------------------------------------------------------------------------
# the cases: (id, argv) with {name} placeholders for bad files and {out} for the output path

CLIP_BAD = [
    "clip_empty",
    "clip_random",
    "clip_text",
    "clip_folder",
    "clip_missing",
    "clip_nul",
    "clip_truncated",
    "clip_zip_of_text",
    "clip_nan_joint",
    "clip_inf_vel",
    "clip_huge_joint",
    "clip_far_joint",
    "clip_one_frame",
    "clip_zero_frames",
    "clip_wrong_shape",
    "clip_wrong_rank",
    "clip_transposed",
    "clip_missing_field",
    "clip_missing_fps",
    "clip_zero_fps",
    "clip_neg_fps",
    "clip_nan_fps",
    "clip_inf_fps",
    "clip_huge_fps",
    "clip_text_fps",
    "clip_array_fps",
    "clip_zero_quat",
    "clip_nonunit_quat",
    "clip_future_schema",
    "clip_dup_names",
    "clip_short_names",
    "clip_object_array",
    "clip_string_joint",
    "clip_complex_joint",
    "clip_wrong_contacts",
    "clip_wrong_joint_names",
]
MJ_BAD = [
    "mj_nan",
    "mj_missing",
    "mj_shape",
    "mj_zero_fps",
    "mj_nan_fps",
    "mj_one_frame",
    "mj_huge_joint",
    "mj_empty_fps",
    "mj_text_fps",
    "clip_empty",
    "clip_random",
    "clip_truncated",
    "clip_folder",
    "clip_missing",
]
PTS_BAD = [
    "pts_empty",
    "pts_random",
    "pts_text",
    "pts_folder",
    "pts_missing",
    "pts_nul",
    "pts_2col",
    "pts_nan",
    "pts_inf",
    "pts_zero",
    "pts_1d",
    "pts_3d",
    "pts_str",
    "pts_single",
    "pts_huge",
    "pts_xyz_text",
    "pts_xyz_nan",
    "pts_csv_ragged",
    "pts_ply_random",
    "pts_unknown_ext",
]
TERRAIN_BAD = [
    "obj_empty",
    "obj_random",
    "obj_text",
    "obj_folder",
    "obj_missing",
    "obj_nul",
    "obj_nan",
    "obj_flat",
    "obj_bad_index",
    "obj_huge",
    "stl_random",
    "ply_text",
    "terrain_bin",
    "json_binary",
    "json_list",
    "json_empty",
    "json_null",
    "json_string",
    "json_nan_box",
    "json_neg_box",
    "json_bad_box",
    "json_boxes_not_list",
    "json_utf16",
    "terrain_dir_empty",
]
MOTION_BAD = [
    "mocap_empty",
    "mocap_random",
    "mocap_text",
    "mocap_folder",
    "mocap_missing",
    "mocap_nul",
    "mocap_shape",
    "mocap_nan",
    "mocap_zero",
    "motion_empty",
    "motion_random",
    "motion_text",
    "motion_missing",
    "motion_clip",
    "bvh_random",
    "bvh_empty",
    "bvh_header_only",
]
POLICY_BAD = [
    "onnx_empty",
    "onnx_random",
    "onnx_text",
    "onnx_folder",
    "onnx_missing",
    "onnx_nul",
    "zip_empty",
    "zip_random",
    "zip_text",
    "zip_missing",
    "zip_of_text",
    "policy_txt",
]
BAD_FLOATS = ["inf", "-inf", "nan", "abc", "", "1e999"]
HOSTILE_NAMES = ["../../evil", "a/b", "..", ".", "a b", "x-y", "", "/abs", "a\\b", "é\n", "$(id)"]


def _cases() -> list[tuple[str, list[str]]]:
    c: list[tuple[str, list[str]]] = []

    def add(case_id: str, *argv: str) -> None:
        c.append((case_id, list(argv)))

    # clip
    for f in CLIP_BAD:
        add(f"clip-info-{f}", "clip", "info", f"{{{f}}}")
        add(f"clip-resample-{f}", "clip", "resample", f"{{{f}}}", "--out", "{out}/c.npz")
        add(f"clip-to-mjlab-{f}", "clip", "to-mjlab", f"{{{f}}}", "--out", "{out}/m.npz")
    for v in BAD_FLOATS + ["0", "-1", "1e9", "1e-9", "100000"]:
        add(
            f"clip-resample-fps={v}",
            "clip",
            "resample",
            "{clip_good}",
            "--fps",
            v,
            "--out",
            "{out}/c.npz",
        )
    add("clip-resample-out-dir", "clip", "resample", "{clip_good}", "--out", "{out_dir}")
    add("clip-resample-out-slash", "clip", "resample", "{clip_good}", "--out", "{out}/x/")
    add("clip-to-mjlab-out-dir", "clip", "to-mjlab", "{clip_good}", "--out", "{out_dir}")
    add(
        "clip-resample-out-under-file", "clip", "resample", "{clip_good}", "--out", "{a_file}/c.npz"
    )
    for f in MJ_BAD:
        add(f"clip-from-mjlab-{f}", "clip", "from-mjlab", f"{{{f}}}", "--out", "{out}/c.npz")
    add("clip-from-mjlab-out-dir", "clip", "from-mjlab", "{clip_good}", "--out", "{out_dir}")
    for target in ["{fifo}", "{long_name}", "/proc/meshmimic/c.npz"]:
        add(f"clip-resample-out={target}", "clip", "resample", "{clip_good}", "--out", target)
        add(f"clip-from-mjlab-out={target}", "clip", "to-mjlab", "{clip_good}", "--out", target)
    add("clip-info-fifo", "clip", "info", "{fifo}")
    add("terrain-info-fifo", "terrain", "info", "{fifo}")
    add("terrain-fit-out-proc", "terrain", "fit", "{pts_good}", "--out", "/proc/meshmimic/t")
    add("export-clip-out-proc", "export", "clip", "{clip_good}", "--out", "/proc/meshmimic/ds")
    add(
        "capture-synth-out-proc",
        "capture",
        "synth",
        "--sequence",
        "climb/0",
        "--out",
        "/proc/meshmimic/cap",
    )
    add("clip-no-action", "clip")
    add("clip-unknown-action", "clip", "explode")
    # terrain
    for f in TERRAIN_BAD + PTS_BAD:
        add(f"terrain-info-{f}", "terrain", "info", f"{{{f}}}")
    for f in PTS_BAD:
        add(f"terrain-fit-{f}", "terrain", "fit", f"{{{f}}}", "--out", "{out}/t")
    for opt, values in {
        "--min-plane-points": ["0", "-1", "abc", "1.5"],
        "--seed": ["-1", "abc", "99999999999999999999"],
        "--noise": BAD_FLOATS + ["0", "-0.1", "1e9"],
    }.items():
        for v in values:
            add(f"terrain-fit{opt}={v}", "terrain", "fit", "{pts_good}", opt, v, "--out", "{out}/t")
    for n in HOSTILE_NAMES[:6]:
        add(
            f"terrain-fit-name={n!r}",
            "terrain",
            "fit",
            "{pts_good}",
            "--name",
            n,
            "--out",
            "{out}/t",
        )
    add("terrain-fit-out-file", "terrain", "fit", "{pts_good}", "--out", "{a_file}")
    # retarget
    for f in MOTION_BAD:
        add(
            f"retarget-motion-{f}",
            "retarget",
            "--motion",
            f"{{{f}}}",
            "--terrain",
            "{terrain_good}",
            "--out",
            "{out}/r.npz",
        )
    for f in TERRAIN_BAD:
        add(
            f"retarget-terrain-{f}",
            "retarget",
            "--motion",
            "{mocap_good}",
            "--terrain",
            f"{{{f}}}",
            "--out",
            "{out}/r.npz",
        )
    for opt, values in {
        "--fps": BAD_FLOATS + ["0", "-30", "1e9"],
        "--clip-fps": BAD_FLOATS + ["0", "-1", "1e9"],
        "--frames": ["a:b", "5:2", "-1:3", "3", "1:2:3", "5:5", "0:-1"],
        "--solver": ["nope", ""],
        "--augment-box": ["-1", "99", "abc"],
        "--augment-height": ["nan", "inf", "-5", "abc"],
    }.items():
        for v in values:
            add(
                f"retarget{opt}={v}",
                "retarget",
                "--motion",
                "{mocap_good}",
                "--terrain",
                "{terrain_good}",
                opt,
                v,
                "--out",
                "{out}/r.npz",
            )
    add(
        "retarget-out-dir",
        "retarget",
        "--motion",
        "{mocap_good}",
        "--terrain",
        "{terrain_good}",
        "--out",
        "{out_dir}",
    )
    add(
        "retarget-augment-height-alone",
        "retarget",
        "--motion",
        "{mocap_good}",
        "--terrain",
        "{terrain_good}",
        "--augment-height",
        "0.5",
        "--out",
        "{out}/r.npz",
    )
    # capture
    synth = ["capture", "synth", "--sequence", "climb/0", "--out", "{out}/cap"]
    for v in ["climb/9", "climb/-1", "climb/", "walk/0", "", "../climb/0", "climb/0x"]:
        add(
            f"capture-synth-sequence={v}", "capture", "synth", "--sequence", v, "--out", "{out}/cap"
        )
    for opt, values in {
        "--width": ["0", "-1", "100000", "abc", "1.5"],
        "--height": ["0", "-240", "100000"],
        "--fps": BAD_FLOATS + ["0", "-1", "1e9"],
        "--scale": BAD_FLOATS + ["0", "-1"],
        "--seed": ["-1", "abc"],
        "--frames": ["5:2", "a:b", "-1:3", "0:999999999", "3"],
        "--noise": ["extreme"],
    }.items():
        for v in values:
            add(f"capture-synth{opt}={v}", *synth, opt, v)
    add("capture-synth-out-file", "capture", "synth", "--sequence", "climb/0", "--out", "{a_file}")
    # reconstruct
    for f in ["capture_empty", "capture_random", "capture_bad_header", "a_file", "clip_missing"]:
        add(f"reconstruct-{f}", "reconstruct", f"{{{f}}}", "--out", "{out}/rec")
    for v in ["{", "[1]", '{"nope": 1}', '{"l_s": "abc"}', '"x"', "null", '{"l_s": NaN}']:
        add(
            f"reconstruct-cfg={v}",
            "reconstruct",
            "{capture_empty}",
            "--cfg",
            v,
            "--out",
            "{out}/rec",
        )
    # build-scene
    add("build-scene-unknown", "build-scene", "Nope", "--out", "{out}/ds")
    add("build-scene-hostile-positional", "build-scene", "../../evil", "--out", "{out}/ds")
    add("build-scene-nothing", "build-scene", "--out", "{out}/ds")
    add(
        "build-scene-motion-without-name",
        "build-scene",
        "--motion",
        "{mocap_good}",
        "--out",
        "{out}/ds",
    )
    for n in HOSTILE_NAMES:
        add(
            f"build-scene-name={n!r}",
            "build-scene",
            "--motion",
            "{mocap_good}",
            "--name",
            n,
            "--out",
            "{out}/ds",
        )
    add(
        "build-scene-name-canonical",
        "build-scene",
        "--motion",
        "{mocap_good}",
        "--name",
        "CB2",
        "--out",
        "{out}/ds",
    )
    for f in MOTION_BAD:
        add(
            f"build-scene-motion-{f}",
            "build-scene",
            "--motion",
            f"{{{f}}}",
            "--name",
            "Mine",
            "--out",
            "{out}/ds",
        )
    for f in TERRAIN_BAD:
        add(
            f"build-scene-terrain-{f}",
            "build-scene",
            "--motion",
            "{mocap_good}",
            "--terrain",
            f"{{{f}}}",
            "--name",
            "Mine",
            "--out",
            "{out}/ds",
        )
    # train / pretrain / bench / eval / drop-state-est
    train = ["train", "--out", "{out}/run", "--scene", "CB2", "--no-tensorboard"]
    add("train-scene-unknown", "train", "--out", "{out}/run", "--scene", "Nope")
    add("train-scene-hostile", "train", "--out", "{out}/run", "--scene", "../../evil")
    add("train-scene-empty", "train", "--out", "{out}/run", "--scene", ",")
    add("train-nothing", "train", "--out", "{out}/run")
    add("train-env-id-unknown", "train", "--out", "{out}/run", "--env-id", "Nope-v0")
    for item in [
        "ppo.batch_size=0",
        "ppo.batch_size=-64",
        'ppo.batch_size="abc"',
        "ppo.batch_size=1.5",
        "ppo.n_steps=0",
        "ppo.n_epochs=0",
        "ppo.learning_rate=-1",
        "ppo.learning_rate=NaN",
        "ppo.gamma=2",
        "ppo.gamma=-0.1",
        "ppo.gae_lambda=1.5",
        "ppo.clip_range=0",
        "ppo.ent_coef=-1",
        "ppo.nope=1",
        "nope=1",
        "noequals",
        "=1",
        "ppo=3",
        "num_envs=0",
        "timesteps=-1",
        'algo="nope"',
        "torch_threads=0",
        "clip_obs=0",
        'device="tpu9"',
        "net_arch=[]",
        "net_arch=[0]",
        'net_arch="abc"',
        "time_limit_min=-1",
        "checkpoint_every=-5",
        "off_policy.buffer_size=0",
        "off_policy.tau=2",
        "env_kwargs=3",
        "seed=-1",
        "eval_episodes=-1",
        'vec_env="x"',
    ]:
        add(f"train-set-{item}", *train, "--set", item)
    for opt, values in {
        "--timesteps": ["0", "-5", "abc", "1.5"],
        "--num-envs": ["0", "-1", "abc", "100000"],
        "--algo": ["nope", ""],
        "--net-arch": ["0", "a,b", "-1,2", ","],
        "--eval-episodes": ["-1", "abc"],
        "--seed": ["-1", "abc"],
        "--init": ["{clip_missing}", "{run_empty}", "{run_random_model}", "{a_file}"],
        "--resume": [
            "{clip_missing}",
            "{run_empty}",
            "{run_bad_config}",
            "{run_config_list}",
            "{a_file}",
        ],
    }.items():
        for v in values:
            add(f"train{opt}={v}", *train, opt, v)
    add(
        "pretrain-unknown",
        "pretrain",
        "--scenes",
        "Nope",
        "--generic-timesteps",
        "10",
        "--finetune-timesteps",
        "10",
        "--out",
        "{out}/pre",
    )
    add(
        "pretrain-zero",
        "pretrain",
        "--scenes",
        "CB2",
        "--generic-timesteps",
        "0",
        "--finetune-timesteps",
        "10",
        "--out",
        "{out}/pre",
    )
    add(
        "pretrain-neg",
        "pretrain",
        "--scenes",
        "CB2",
        "--generic-timesteps",
        "10",
        "--finetune-timesteps",
        "-1",
        "--out",
        "{out}/pre",
    )
    add(
        "pretrain-hostile",
        "pretrain",
        "--scenes",
        "../x",
        "--generic-timesteps",
        "10",
        "--finetune-timesteps",
        "10",
        "--out",
        "{out}/pre",
    )
    bench = ["bench", "--out", "{out}/bench"]
    add("bench-unknown-scene", *bench, "--scenes", "Nope", "--timesteps", "10")
    add("bench-zero-timesteps", *bench, "--scenes", "CB2", "--timesteps", "0")
    add("bench-workers-0", *bench, "--scenes", "CB2", "--timesteps", "10", "--workers", "0")
    add("bench-algo", *bench, "--scenes", "CB2", "--timesteps", "10", "--algos", "nope")
    add("bench-seeds-a", *bench, "--scenes", "CB2", "--timesteps", "10", "--seeds", "a")
    add("bench-seeds-neg", *bench, "--scenes", "CB2", "--timesteps", "10", "--seeds", "-1")
    add("bench-set", *bench, "--scenes", "CB2", "--timesteps", "10", "--set", "ppo.batch_size=0")
    add("bench-hostile", *bench, "--scenes", "../../x", "--timesteps", "10")
    for f in [
        "clip_missing",
        "run_empty",
        "run_bad_config",
        "run_config_list",
        "run_config_nofield",
        "a_file",
    ]:
        add(f"eval-{f}", "eval", f"{{{f}}}", "--out", "{out}/ev")
        add(f"drop-state-est-{f}", "drop-state-est", f"{{{f}}}", "--out", "{out}/ds")
    for opt, v in [
        ("--episodes", "0"),
        ("--episodes", "-1"),
        ("--video-stride", "0"),
        ("--episodes", "abc"),
        ("--scene", "Nope"),
    ]:
        add(f"eval{opt}={v}", "eval", "{run_empty}", opt, v, "--out", "{out}/ev")
    # export-policy / deploy
    for f in ["clip_missing", "run_empty", "run_random_model", "a_file"]:
        add(f"export-policy-{f}", "export-policy", f"{{{f}}}", "--out", "{out}/b")
    for f in ["clip_random", "clip_truncated", "clip_huge_joint", "clip_one_frame"]:
        add(
            f"export-policy-replay-{f}", "export-policy", "--replay", f"{{{f}}}", "--out", "{out}/b"
        )
    add("export-policy-replay-scene", "export-policy", "--replay", "Nope", "--out", "{out}/b")
    for f in [
        "bundle_empty",
        "bundle_kp_abc",
        "bundle_kp_short",
        "bundle_kp_nan",
        "bundle_hz_zero",
        "bundle_hz_str",
        "bundle_meta_list",
        "bundle_meta_random",
        "clip_missing",
        "a_file",
    ]:
        add(
            f"deploy-{f}",
            "deploy",
            "--bundle",
            f"{{{f}}}",
            "--backend",
            "sim2sim",
            "--duration",
            "0.1",
            "--summary",
            "{out}/s.json",
        )
    # export
    roll = ["export", "rollouts", "--scene", "CB2", "--out", "{out}/ds"]
    for opt, values in {
        "--episodes": ["0", "-1", "abc"],
        "--max-steps": ["-1", "0", "abc"],
        "--seed": ["-1", "abc"],
    }.items():
        for v in values:
            extra = [] if opt == "--episodes" else ["--episodes", "1"]
            add(f"export-rollouts{opt}={v}", *roll, opt, v, *extra)
            add(
                f"export-short{opt}={v}",
                "export",
                "--scene",
                "CB2",
                "--out",
                "{out}/ds",
                opt,
                v,
                *extra,
            )
    add(
        "export-rollouts-scene-unknown",
        "export",
        "rollouts",
        "--scene",
        "Nope",
        "--episodes",
        "1",
        "--out",
        "{out}/ds",
    )
    add(
        "export-rollouts-scene-hostile",
        "export",
        "rollouts",
        "--scene",
        "../../x",
        "--episodes",
        "1",
        "--out",
        "{out}/ds",
    )
    add(
        "export-rollouts-env-unknown",
        "export",
        "rollouts",
        "--env",
        "Nope-v0",
        "--episodes",
        "1",
        "--out",
        "{out}/ds",
    )
    for f in POLICY_BAD:
        add(f"export-rollouts-policy-{f}", *roll, "--episodes", "1", "--policy", f"{{{f}}}")
    add(
        "export-rollouts-out-file",
        "export",
        "rollouts",
        "--scene",
        "CB2",
        "--episodes",
        "1",
        "--out",
        "{a_file}",
    )
    add(
        "export-rollouts-append-not-dataset",
        "export",
        "rollouts",
        "--scene",
        "CB2",
        "--episodes",
        "1",
        "--append",
        "--out",
        "{ds_not_dataset}",
    )
    add(
        "export-rollouts-overwrite-not-dataset",
        "export",
        "rollouts",
        "--scene",
        "CB2",
        "--episodes",
        "1",
        "--overwrite",
        "--out",
        "{ds_not_dataset}",
    )
    add("export-missing-episodes", "export", "--scene", "CB2", "--out", "{out}/ds")
    for f in CLIP_BAD:
        add(f"export-clip-{f}", "export", "clip", f"{{{f}}}", "--out", "{out}/ds")
    for f in [
        "terrain_bin",
        "obj_empty",
        "obj_random",
        "obj_text",
        "obj_folder",
        "obj_missing",
        "obj_nan",
        "obj_bad_index",
        "obj_huge",
        "stl_random",
        "json_binary",
    ]:
        add(
            f"export-clip-terrain-{f}",
            "export",
            "clip",
            "{clip_good}",
            "--terrain",
            f"{{{f}}}",
            "--out",
            "{out}/ds",
        )
    for n in HOSTILE_NAMES[:6]:
        add(
            f"export-clip-scene-name={n!r}",
            "export",
            "clip",
            "{clip_good}",
            "--scene-name",
            n,
            "--out",
            "{out}/ds",
        )
    add("export-clip-scene-unknown", "export", "clip", "--scene", "Nope", "--out", "{out}/ds")
    add("export-clip-scene-hostile", "export", "clip", "--scene", "../../x", "--out", "{out}/ds")
    add("export-clip-none", "export", "clip", "--out", "{out}/ds")
    add("export-clip-two", "export", "clip", "{clip_good}", "--scene", "CB2", "--out", "{out}/ds")
    add(
        "export-clip-append-not-dataset",
        "export",
        "clip",
        "{clip_good}",
        "--append",
        "--out",
        "{ds_not_dataset}",
    )
    add("export-clip-out-file", "export", "clip", "{clip_good}", "--out", "{a_file}")
    for f in [
        "ds_empty",
        "ds_random_info",
        "ds_info_list",
        "ds_info_nofeatures",
        "ds_not_dataset",
        "clip_missing",
        "a_file",
        "ds_trunc_data",
        "ds_trunc_episodes",
        "ds_trunc_tasks",
        "ds_no_tasks",
        "ds_no_data",
        "ds_random_data",
        "ds_wrong_totals",
        "ds_wrong_version",
        "ds_wrong_fps",
        "ds_features_list",
        "ds_fps_str",
    ]:
        add(f"export-info-{f}", "export", "info", f"{{{f}}}")
        if f not in ("ds_empty", "clip_missing"):  # appending to nothing creates the dataset
            add(
                f"export-clip-append-{f}",
                "export",
                "clip",
                "{clip_good}",
                "--append",
                "--out",
                f"{{{f}}}",
            )
    # assets / demo / top level
    add("assets-fetch-unknown", "assets", "fetch", "nope")
    add("demo-sequence", "demo", "--sequence", "9", "--out", "{out}/demo")
    add("demo-sequence-neg", "demo", "--sequence", "-1", "--out", "{out}/demo")
    add("unknown-command", "explode")
    add("unknown-option", "clip", "info", "{clip_good}", "--nope")
    return c


CASES = _cases()
# inputs a case only reads; the output folder must stay empty
_IDS = [case_id for case_id, _ in CASES]
assert len(set(_IDS)) == len(_IDS), "duplicate case ids"


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    """``cli.main(argv)`` in-process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            code = cli.main(argv)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="session")
def good(tmp_path_factory, bad) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("good_inputs")
    pts = np.random.default_rng(0).uniform(-1, 1, (500, 3))
    pts[:, 2] = 0.0
    np.save(root / "points.npy", pts)
    mocap = np.zeros((24, 53, 3))
    mocap[..., 2] = np.linspace(0, 1.6, 53)[None, :]
    np.save(root / "mocap.npy", mocap)
    return {
        "pts_good": root / "points.npy",
        "terrain_good": SCENE,
        "mocap_good": root / "mocap.npy",
    }


def _fill(argv: list[str], files: dict[str, Path], out: Path, out_dir: Path) -> list[str]:
    names = {k: str(v) for k, v in files.items()}
    names.update(out=str(out), out_dir=str(out_dir))
    return [re.sub(r"\{(\w+)\}", lambda m: names.get(m[1], m[0]), a) for a in argv]


def _snapshot(folder: Path) -> dict[str, float]:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*")}


def _state(path: Path):
    try:
        return _snapshot(path) if path.is_dir() else path.stat().st_mtime_ns
    except OSError:  # missing, or a name too long to exist
        return None


@pytest.mark.parametrize("argv", [a for _, a in CASES], ids=_IDS)
def test_bad_input_one_line(argv, bad, good, tmp_path, monkeypatch):
    files = {**bad, **good}
    out = tmp_path / "out"
    out.mkdir()
    out_dir = tmp_path / "an_existing_folder"
    out_dir.mkdir()
    datasets = tmp_path / "datasets"  # build-scene's default --out
    monkeypatch.chdir(tmp_path)
    inputs = {k: _state(v) for k, v in bad.items()}
    before_tmp = set(os.listdir(tmp_path))
    code, stdout, stderr = run_cli(_fill(argv, files, out, out_dir))
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert "Traceback" not in stderr, stderr
    assert code == 2, f"exit {code}; stderr: {stderr!r}; stdout: {stdout[-300:]!r}"
    assert len(lines) == 1, f"{len(lines)} lines on stderr: {stderr!r}"
    assert lines[0].startswith("meshmimic"), lines[0]
    assert "error" in lines[0], lines[0]
    # nothing written: the output folder, the given existing folder and the cwd hold nothing new
    assert not any(out.iterdir()), sorted(p.name for p in out.rglob("*"))
    assert not any(out_dir.iterdir()), sorted(p.name for p in out_dir.rglob("*"))
    assert not datasets.exists() or not any(datasets.iterdir())
    assert set(os.listdir(tmp_path)) <= before_tmp | {"datasets"}, set(os.listdir(tmp_path))
    # the inputs are untouched (an append or overwrite onto a bad folder must not change it)
    after = {k: _state(v) for k, v in bad.items()}
    assert after == inputs, [k for k in inputs if after[k] != inputs[k]]
    parent_leftovers = [
        p.name for p in Path(bad["a_file"]).parent.iterdir() if p.name.startswith(".")
    ]
    assert not parent_leftovers, parent_leftovers


def test_case_count():
    """The issue asks for >= 300 bad inputs; keep the set broad."""
    assert len(CASES) >= 300, len(CASES)
