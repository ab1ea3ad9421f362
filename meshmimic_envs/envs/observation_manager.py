"""The observation manager of the tracking env: the groups' term layout (``observation_structure``),
the plan that turns the step's quantities into the groups (the critic written by the step kernel,
the policy taken from it with its noise) and the observation of a step."""

from __future__ import annotations

import functools
import operator

import numpy as np
from gymnasium import spaces

from meshmimic_envs.envs.terms import observations as o


def _bind(func, params: dict):
    """``func(env, **params)`` as a one-argument callable; ``func`` itself when ``params`` is empty
    (a plain call skips building the keyword dict every step)."""
    return functools.partial(func, **params) if params else func


def _raveled(term, env) -> np.ndarray:
    """``term(env)`` flattened to 1-D (for observation terms that return scalars or 2-D arrays)."""
    return np.ravel(term(env))


class ObservationManager:
    """The observation part of :class:`~meshmimic_envs.envs.tracking.MeshMimicEnv` (a mixin over
    its attributes): built once from ``cfg.observations``, then one :meth:`_observe` a step."""

    def _build_observation_layout(self) -> None:
        """Slices of every term. Each distinct term is evaluated once per step; a group is then a
        single ``np.concatenate`` of its terms' values (cast to float32), so groups share their
        common terms."""
        self.observation_structure: dict[str, dict[str, slice]] = {}
        self._obs_noise, self._obs_gather = {}, {}
        self._obs_terms: list[tuple] = []  # distinct (term(env), size)
        keys: dict[tuple, int] = {}
        spaces_ = {}
        for group, terms in self.cfg.observations.items():
            layout, members, start, noise = {}, [], 0, []
            for name, term in terms.items():
                key = (name, term.func, repr(sorted(term.params.items())))
                if key not in keys:
                    call = _bind(term.func, term.params)
                    value = np.asarray(call(self))
                    if value.ndim != 1:  # scalars and (n, m) arrays: flattened every step
                        call = functools.partial(_raveled, call)
                    keys[key] = len(self._obs_terms)
                    self._obs_terms.append((call, value.size))
                k = keys[key]
                n = self._obs_terms[k][1]
                layout[name] = slice(start, start + n)
                members.append(k)
                noise.append(np.full(n, term.noise if group == "policy" else 0.0))
                start += n
            self.observation_structure[group] = layout
            self._obs_gather[group] = members
            scale = np.concatenate(noise).astype(np.float32) if noise else np.zeros(0, np.float32)
            if self.cfg.policy_noise and np.any(scale):
                lo, hi = np.flatnonzero(scale)[[0, -1]]
                self._obs_noise[group] = (
                    slice(lo, hi + 1),
                    2.0 * scale[lo : hi + 1],
                    scale[lo : hi + 1],
                )
            else:
                self._obs_noise[group] = None
            spaces_[group] = spaces.Box(-np.inf, np.inf, (start,), np.float32)
        self.observation_space = spaces.Dict(spaces_)
        self._plan_observation_groups()

    def _plan_observation_groups(self) -> None:
        """A group whose terms all appear in a larger group (the policy's in the critic's) is one
        ``take`` from that group's array instead of a concatenate of its own (a slice copy when
        its terms are a contiguous run of that group, as the default policy is of the critic).

        Noise: each noisy group has a float32 vector of its size holding ``-0.0`` outside its
        noisy span and the step's draw inside; the group is its gathered values plus that vector
        (adding ``-0.0`` leaves every float, zeros' signs included, as it is)."""
        gather, sizes = self._obs_gather, [n for _, n in self._obs_terms]
        self._obs_concat, self._obs_take = [], []
        self._obs_noise_draws, pads = [], {}
        for group, noise in self._obs_noise.items():
            if noise is None:
                continue
            span, twice, half = noise
            pad = np.full(self.observation_space[group].shape[0], -0.0, np.float32)
            self._obs_noise_draws.append((twice, half, pad[span]))  # draw: a view of the pad
            pads[group] = pad
        for group, members in gather.items():
            supersets = [
                g
                for g, other in gather.items()
                if len(other) > len(members) >= 1
                and set(members) <= set(other)
                and len(set(other)) == len(other)
            ]
            if not supersets:  # None: all the terms, in order (the list of values as it is)
                every = members == list(range(len(sizes)))
                self._obs_concat.append((group, None if every else members, pads.get(group)))
                continue
            source = max(supersets, key=lambda g: len(gather[g]))
            starts = np.cumsum([0] + [sizes[k] for k in gather[source]])
            at = {k: starts[i] for i, k in enumerate(gather[source])}
            index = np.concatenate([np.arange(at[k], at[k] + sizes[k]) for k in members])
            if np.array_equal(index, np.arange(index[0], index[0] + len(index))):
                index = slice(int(index[0]), int(index[0]) + len(index))  # a contiguous run
            self._obs_take.append((group, source, index, pads.get(group)))
        # terms that return an env attribute as it is are read with one attrgetter (a called
        # term's slot holds a placeholder attribute, then its value)
        calls = [term for term, _ in self._obs_terms]
        self._obs_called = [(i, c) for i, c in enumerate(calls) if not hasattr(c, "reads")]
        names = [getattr(c, "reads", "action") for c in calls]
        self._obs_read = operator.attrgetter(*names) if len(names) > 1 else None
        self._obs_calls = calls
        self._plan_kernel_observation()

    def _plan_kernel_observation(self) -> None:
        """When the one concatenated group (the critic's; the policy is taken from it) holds only
        terms the step kernel can copy (the default terms, without params), the kernel writes it
        (``kernel.OBS_SOURCES``) and :meth:`_observe` copies that buffer instead of gathering and
        concatenating the terms: the same float64 values cast to float32 in the same places."""
        at, nj = self._readout_offsets, self.num_joints
        sources = {  # term function -> (source, offset); sizes from the terms' values
            o.ref_joint_pos: (0, 0),
            o.ref_joint_vel: (1, 0),
            o.ref_anchor_pos_b: (2, 0),
            o.ref_anchor_ori_b: (2, 3),
            o.base_lin_vel_b: (2, 9),
            o.base_ang_vel_b: (3, 3),
            o.joint_pos_rel: (5, at["joint_pos"]),
            o.joint_vel: (4, at["joint_vel"]),
            o.last_action: (6, 0),
            o.body_pos_b: (4, at["body_pos_b"]),
            o.body_ori_b: (7, 0),
            o.height_scan: (8, 0),
            o.anchor_pos_w: (4, at["anchor_pos_w"]),
        }
        self._obs_kernel_group = None
        if len(self._obs_concat) != 1 or self._obs_concat[0][2] is not None:
            return  # several concatenated groups, or a noisy one: the term path
        group, members, _ = self._obs_concat[0]
        plan = []
        for k in range(len(self._obs_terms)) if members is None else members:
            call, size = self._obs_terms[k]
            if call not in sources or (call is o.joint_pos_rel and size != nj):
                return  # a term with params (a partial) or another function
            plan.append((*sources[call], size))
        self._obs_plan = np.array(plan, dtype=np.int64).reshape(-1, 3)
        self._obs_buffer = np.zeros(int(self._obs_plan[:, 2].sum()), np.float32)
        self._obs_kernel_group = group
        self._read_step()  # fill the buffer for an observation before the first reset

    def _observe(self) -> dict[str, np.ndarray]:
        if self._obs_kernel_group is not None:
            return self._observe_kernel()
        if self._obs_read is None:
            values = [term(self) for term in self._obs_calls]
        else:
            values = list(self._obs_read(self))
            for i, term in self._obs_called:
                values[i] = term(self)
        for twice, half, draw in self._obs_noise_draws:  # noisy groups in their configured order
            # U(-n, n) = 2 n U(0, 1) - n over the span of noisy terms (a view of the group's pad)
            self.np_random.random(len(draw), dtype=np.float32, out=draw)
            np.multiply(twice, draw, out=draw)
            draw -= half
        out = dict.fromkeys(self._obs_gather)  # the groups in their configured order
        for group, members, pad in self._obs_concat:
            # one concatenate per group, cast to float32 as it copies: a new array
            arr = (
                np.concatenate(
                    values if members is None else [values[k] for k in members],
                    dtype=np.float32,
                    casting="same_kind",
                )
                if members != []
                else np.zeros(0, np.float32)
            )
            if pad is not None:
                np.add(arr, pad, out=arr)
            out[group] = arr
        return self._take_groups(out)

    def _take_groups(self, out: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Fill the groups made of another group's terms (``_obs_take``) into ``out``: a
        contiguous run is a copy (or its sum with the noise), other runs a ``take``."""
        for group, source, index, pad in self._obs_take:  # a group of another group's terms
            src = out[source]
            if type(index) is slice:  # a contiguous run: a copy, or its sum with the noise
                out[group] = src[index].copy() if pad is None else np.add(src[index], pad)
            else:
                arr = out[group] = src.take(index)
                if pad is not None:
                    np.add(arr, pad, out=arr)
        return out

    def _observe_kernel(self) -> dict[str, np.ndarray]:
        """:meth:`_observe` when the step kernel wrote the concatenated group
        (:meth:`_plan_kernel_observation`): its buffer copied, the other groups taken from it
        with their noise, drawn as :meth:`_observe` draws it."""
        for twice, half, draw in self._obs_noise_draws:
            self.np_random.random(len(draw), dtype=np.float32, out=draw)
            np.multiply(twice, draw, out=draw)
            draw -= half
        out = dict.fromkeys(self._obs_gather)
        out[self._obs_kernel_group] = self._obs_buffer.copy()
        return self._take_groups(out)

    def _observe_rows(self, rows: dict[str, np.ndarray]) -> bool:
        """:meth:`_observe_kernel` written into ``rows`` (group -> this robot's row of the
        batch's ``(N, n)`` arrays) instead of new arrays: the same draws and the same float32
        operations, without the per-robot copies and the batch's stack. False (nothing written,
        nothing drawn) when the step kernel does not write the observation (:meth:`_observe`
        then)."""
        if self._obs_kernel_group is None:
            return False
        for twice, half, draw in self._obs_noise_draws:
            self.np_random.random(len(draw), dtype=np.float32, out=draw)
            np.multiply(twice, draw, out=draw)
            draw -= half
        np.copyto(rows[self._obs_kernel_group], self._obs_buffer)
        for group, source, index, pad in self._obs_take:
            src, row = rows[source], rows[group]
            if type(index) is slice:
                if pad is None:
                    np.copyto(row, src[index])
                else:
                    np.add(src[index], pad, out=row)
            else:
                np.take(src, index, out=row)
                if pad is not None:
                    np.add(row, pad, out=row)
        return True
