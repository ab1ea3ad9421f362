"""A scene recipe's edits of a captured window: an arm freed, then an authored jump prepended."""

from __future__ import annotations

from dataclasses import asdict

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.human.motion import HumanMotion
from meshmimic_envs.motions.arm import ArmEdit, arm_clearance, free_arm
from meshmimic_envs.motions.skeleton import to_body_parts
from meshmimic_envs.motions.splice import PrependJump, prepend_jump_onto_box


def edit_capture(
    motion: HumanMotion,
    terrain,
    *,
    clock_start: float = 0.0,
    free_arm_edit: ArmEdit | None = None,
    prepend_jump: PrependJump | None = None,
    min_arm_clearance: float = 0.05,
) -> tuple[HumanMotion, dict]:
    """A recipe's edits of a captured motion window, in this order: one arm freed
    (:func:`free_arm`, ``free_arm_edit`` with times on the capture's clock), then an authored jump
    prepended (:func:`prepend_jump_onto_box` with the arguments in ``prepend_jump``).

    ``clock_start`` is the capture time of the window's first frame, s. Returns the edited motion
    and a report whose ``motion_parts`` lists, on the output clock, which seconds are authored,
    captured or edited.

    Raises:
        InvalidConfig: an edit that does not fit, or a freed arm that comes closer to the terrain
            than ``min_arm_clearance`` m (it would touch where the capture did not).
    """
    report: dict = {}
    parts: list[dict] = []
    out = to_body_parts(motion)
    shift = 0.0
    arm = None
    if free_arm_edit is not None:
        edit = free_arm_edit
        local = ArmEdit(
            side=edit.side,
            start=edit.start - clock_start,
            end=edit.end - clock_start,
            fade=edit.fade,
            donor=edit.donor - clock_start,
        )
        out = free_arm(out, local)
        lo, hi = (
            int(round(x * out.fps)) for x in (local.start + local.fade, local.end - local.fade)
        )
        clear = float(arm_clearance(out.slice(lo, hi + 1), terrain, local.side).min())
        if clear < min_arm_clearance:
            raise InvalidConfig(
                f"edit_capture: the freed {edit.side} arm comes {clear:.3f} m from the terrain "
                f"(< {min_arm_clearance} m); choose another donor frame (best_donor)"
            )
        arm = (edit, local)
        report["free_arm"] = {**asdict(edit), "min_clearance_m": clear}
    if prepend_jump is not None:
        out, splice_report = prepend_jump_onto_box(out, terrain, **asdict(prepend_jump))
        report["prepend_jump"] = asdict(splice_report)
        shift = splice_report.jump_frames / out.fps
        blend = (splice_report.blend_frames - 1) / out.fps
        parts.append({"seconds": [0.0, shift], "origin": "authored, not captured"})
        parts.append({"seconds": [shift, shift + blend], "origin": "cross-fade"})
        start = shift + blend
    else:
        start = 0.0
    end = out.duration
    if arm is not None:
        edit, local = arm
        a, b = local.start + shift, local.end + shift
        parts += [
            {"seconds": [start, a], "origin": "captured"},
            {"seconds": [a, b], "origin": f"captured, {edit.side} arm edited"},
            {"seconds": [b, end], "origin": "captured"},
        ]
    else:
        parts.append({"seconds": [start, end], "origin": "captured"})
    for p in parts:
        p["seconds"] = [round(float(s), 3) for s in p["seconds"]]
    report["motion_parts"] = parts
    return out, report
