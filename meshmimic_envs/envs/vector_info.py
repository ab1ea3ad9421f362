"""Gymnasium's vector ``info`` of the batched env (``envs/vector.py``): each scalar key of the
robots' infos as an ``(N,)`` array with its ``_<key>`` mask, built from the robots' dicts or, for
the default MDP's stepped robots, straight from the step's arrays (a mixin of
:class:`~meshmimic_envs.envs.vector.MeshMimicVectorEnv`)."""

from __future__ import annotations

import numpy as np


def _info_dtype(value) -> np.dtype:
    """The vector array's dtype for one robot's scalar info value: bool, int64 or float64."""
    if isinstance(value, (bool, np.bool_)):
        return np.dtype(bool)
    if isinstance(value, (int, np.integer)):
        return np.dtype(np.int64)
    return np.dtype(np.float64)


class VectorInfo:
    """The batch's ``info`` builders (module docstring), over ``num_envs`` and ``envs``."""

    def _info_dicts(self, parts, robots: list[int] | None = None) -> list:
        """The robots' info dicts of :meth:`_step_batch`'s ``parts`` (all robots, or a list
        holding the dicts of ``robots`` only): the default MDP's from its arrays, ``{"frame",
        *reward_<k>, *error_<k>, *termination_<k>}`` as the single env gives them."""
        infos, mdp = parts
        if mdp is None:
            return infos
        out = list(infos)
        stepped, frames, values, errors, hits = mdp
        keys = self.envs[0].term_manager.info_keys
        want = None if robots is None else set(robots)
        for i, f, v, e, h in zip(
            stepped, frames, values.tolist(), errors.tolist(), hits.tolist(), strict=True
        ):
            if want is None or i in want:
                out[i] = dict(zip(keys, [f, *v, *e, *h], strict=True))
        return out

    def _vector_info_parts(self, parts) -> dict[str, np.ndarray]:
        """:meth:`_vector_info` of :meth:`_step_batch`'s ``parts`` (equal to it over
        :meth:`_info_dicts`), the default MDP's stepped robots taken from their arrays as one
        group, without building their dicts."""
        infos, mdp = parts
        if mdp is None:
            return self._vector_info(infos)
        n = self.num_envs
        stepped, frames, values, errors, hits = mdp
        keys = self.envs[0].term_manager.info_keys
        columns = [np.array(frames, np.int64), *values.T, *errors.T, *hits.T]
        if len(stepped) == n:  # _vector_info_same_keys' form
            mask = np.ones(n, bool)
            mask.flags.writeable = False
            out = {}
            for key, col in zip(keys, columns, strict=True):
                out[key], out["_" + key] = col, mask
            return out
        # the stepped robots' columns as rows of three (keys, N) tables (zeros elsewhere)
        full = np.zeros((len(columns) - 5, n))
        full[:, stepped] = np.concatenate([values, errors], axis=1).T
        flags = np.zeros((4, n), bool)
        flags[:, stepped] = hits.T
        frame = np.zeros(n, np.int64)
        frame[stepped] = frames
        mask = np.zeros(n, bool)
        mask[stepped] = True
        mask.flags.writeable = False  # shared by the stepped robots' keys
        step_cols = [frame, *full, *flags]
        groups: dict[tuple, list[int]] = {}
        for i, inf in enumerate(infos):
            if inf:
                groups.setdefault(tuple(inf), []).append(i)
        order = [(stepped[0], None, keys)] + [(r[0], g, g) for g, r in groups.items()]
        order.sort(key=lambda part: part[0])
        shared = {k for g in groups for k in g}  # keys of several groups: masks of their own
        out: dict[str, np.ndarray] = {}
        for _, group, names in order:
            if group is None:  # the stepped robots
                for key, col in zip(names, step_cols, strict=True):
                    if key in out:
                        if out[key].dtype != col.dtype:  # several types: key by key
                            return self._vector_info_general(self._info_dicts(parts))
                        out[key][stepped] = col[stepped]
                        out["_" + key][stepped] = True
                    else:
                        out[key] = col
                        out["_" + key] = mask.copy() if key in shared else mask
                continue
            robots = groups[group]
            try:
                table = np.array([list(infos[i].values()) for i in robots], dtype=np.float64)
            except (TypeError, ValueError):
                return self._vector_info_general(self._info_dicts(parts))
            if table.ndim != 2:
                return self._vector_info_general(self._info_dicts(parts))
            row = infos[robots[0]]
            for j, key in enumerate(group):
                dtype = _info_dtype(row[key])
                if key in out and out[key].dtype != dtype:
                    return self._vector_info_general(self._info_dicts(parts))
                if key not in out:
                    out[key], out["_" + key] = np.zeros(n, dtype), np.zeros(n, bool)
                elif not out["_" + key].flags.writeable:
                    out["_" + key] = out["_" + key].copy()
                out[key][robots] = table[:, j]
                out["_" + key][robots] = True
        return out

    def _vector_info(self, infos: list[dict | None]) -> dict[str, np.ndarray]:
        """Gymnasium's vector info: each scalar key as an ``(N,)`` array plus its ``_key`` mask.

        The robots are grouped by their key tuple (at a step, the robots that stepped share one,
        the robots that reset another): one ``(robots, keys)`` table per group instead of a
        Python loop per key and robot."""
        n = self.num_envs
        groups: dict[tuple, list[int]] = {}
        for i, inf in enumerate(infos):
            if inf:
                groups.setdefault(tuple(inf), []).append(i)
        out: dict[str, np.ndarray] = {}
        if len(groups) == 1 and len(next(iter(groups.values()))) == n:
            return self._vector_info_same_keys(infos)
        try:
            for keys, robots in groups.items():
                first = infos[robots[0]]
                table = np.array([list(infos[i].values()) for i in robots], dtype=np.float64)
                if table.ndim != 2:
                    raise ValueError("a non-scalar info entry")
                for j, key in enumerate(keys):
                    dtype = _info_dtype(first[key])
                    if key in out and out[key].dtype != dtype:
                        raise TypeError(f"info {key!r} has values of several types")
                    if key not in out:
                        out[key], out["_" + key] = np.zeros(n, dtype), np.zeros(n, bool)
                    out[key][robots] = table[:, j]
                    out["_" + key][robots] = True
        except (TypeError, ValueError):  # a non-scalar entry: the general path
            return self._vector_info_general(infos)
        return out

    def _vector_info_same_keys(self, infos: list[dict]) -> dict[str, np.ndarray]:
        """:meth:`_vector_info` of the common step: every robot has the same scalar keys (in the
        same order): one table, a column per key, one mask shared by every key."""
        first = infos[0]
        try:
            table = np.array([list(inf.values()) for inf in infos], dtype=np.float64)
        except (TypeError, ValueError):  # a non-scalar entry: the general path
            return self._vector_info_general(infos)
        if table.ndim != 2:
            return self._vector_info_general(infos)
        mask = np.ones(self.num_envs, bool)
        mask.flags.writeable = False
        out = {}
        for j, (key, v) in enumerate(first.items()):
            col = table[:, j]
            if isinstance(v, (bool, np.bool_)):
                col = col.astype(bool)
            elif isinstance(v, (int, np.integer)):
                col = col.astype(np.int64)
            out[key], out["_" + key] = col, mask
        return out

    def _vector_info_general(self, infos: list[dict | None]) -> dict[str, np.ndarray]:
        """:meth:`_vector_info` for infos with non-scalar entries: key by key."""
        out = {}
        keys = dict.fromkeys(k for inf in infos if inf for k in inf)
        for key in keys:
            vals = [inf.get(key) if inf else None for inf in infos]
            mask = np.array([v is not None for v in vals])
            kind = next(type(v) for v in vals if v is not None)
            dtype = bool if kind in (bool, np.bool_) else None
            fill = False if dtype is bool else 0
            out[key] = np.array([fill if v is None else v for v in vals], dtype=dtype)
            out["_" + key] = mask
        return out
