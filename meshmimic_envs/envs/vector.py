"""``MeshMimicVectorEnv``: N tracking robots in one process, a native Gymnasium ``VectorEnv``.

``gymnasium.make_vec("MeshMimic-CB2-v0", num_envs=N, vectorization_mode="vector_entry_point")``
builds one. Each robot is a :class:`~meshmimic_envs.envs.tracking.MeshMimicEnv` (its own
``MjData``, generator, start-frame sampler and randomised model fields); a step runs the robots'
steps on a thread pool of ``threads`` workers, robot ``i`` on worker ``i % threads``, over that
worker's compiled model (:func:`make_robots`). MuJoCo's
``mj_step`` and the compiled kernel (``envs/kernel.py``, ``nogil``) release the GIL, so the
physics of different robots runs in parallel while their Python parts take turns. Every robot
runs exactly the arithmetic of a single env, so with the same seeds the batch reproduces N
single envs bit for bit (``tests/test_vector.py``).

One compiled model per worker, not per robot: a model is about 71 MB (CB2), and domain
randomisation makes two of its fields per robot (friction, the torso's centre of mass), so the
robots of a worker take turns on its model, each writing its fields before its MuJoCo calls
(``envs/simulation.py``).

Autoreset follows Gymnasium 1.x (``metadata["autoreset_mode"]``): ``NEXT_STEP`` (the default: the
step after an episode ended resets that robot, ignores its action and returns its reset
observation with reward 0), ``SAME_STEP`` (the ending step resets at once and returns the reset
observation; the last one is in ``info["final_obs"]``, its info in ``info["final_info"]``) or
``DISABLED`` (``reset(options={"reset_mask": mask})`` resets the chosen robots).

Observations are the single env's ``Dict(policy, critic)`` batched: ``(N, n)`` float32 per
group. ``info`` holds each scalar entry of the robots' infos as an ``(N,)`` array with its
``_<key>`` mask (Gymnasium's vector info).
"""

from __future__ import annotations

import copy
import os
from concurrent.futures import ThreadPoolExecutor, wait
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from meshmimic_envs.envs import robot_step
from meshmimic_envs.envs.simulation import ModelSlot
from meshmimic_envs.envs.terms import fused
from meshmimic_envs.envs.tracking import MeshMimicEnv
from meshmimic_envs.envs.vector_info import VectorInfo
from meshmimic_envs.errors import InvalidAction, InvalidConfig


def make_robots(env_kwargs: list[dict[str, Any]], threads: int) -> list[MeshMimicEnv]:
    """The robots of a batch: robot ``i`` is ``MeshMimicEnv(**env_kwargs[i])`` on the model of
    worker ``i % threads``. Robots with equal kwargs share the scene, the reference and, per
    worker, one compiled model (``envs/simulation.py``): ``threads`` models per distinct kwargs
    instead of one per robot, and one scene load and compile instead of N."""
    slots = max(1, min(int(threads), len(env_kwargs)))
    groups: list[tuple[dict, MeshMimicEnv, dict[int, ModelSlot]]] = []
    robots = []
    for i, kwargs in enumerate(env_kwargs):
        group = next((g for g in groups if _same_kwargs(g[0], kwargs)), None)
        if group is None:
            env = MeshMimicEnv(**kwargs)
            groups.append((kwargs, env, {i % slots: env._slot}))
        else:
            _, template, models = group
            slot = models.get(i % slots)
            if slot is None:  # this worker's copy of the compiled model
                slot = models[i % slots] = ModelSlot(copy.copy(template.model))
            env = MeshMimicEnv._sibling(template, slot)
        robots.append(env)
    return robots


def _same_kwargs(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two robots' kwargs are equal (values that cannot say, such as arrays: not)."""
    if a is b:
        return True
    try:
        return bool(a == b)
    except (TypeError, ValueError):
        return False


def default_threads(num_envs: int) -> int:
    """Worker threads for ``num_envs`` robots: the cores this process may use, at most one per
    robot."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, num_envs))


class MeshMimicVectorEnv(VectorInfo, VectorEnv):
    """N MeshMimic tracking robots stepped together (module docstring).

    ``MeshMimicVectorEnv(num_envs=1, *, threads=None, autoreset_mode=AutoresetMode.NEXT_STEP,
    max_episode_steps=None, **env_kwargs)``: ``env_kwargs`` are
    :class:`~meshmimic_envs.envs.tracking.MeshMimicEnv`'s (``scene=``, ``cfg=``, ``play=``, ...);
    ``threads`` the worker threads (default :func:`default_threads`; 1 steps in the calling
    thread); ``max_episode_steps`` truncates an episode after that many steps (as Gymnasium's
    ``TimeLimit`` does for a single env; None: at the clip's end only)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        *,
        threads: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        max_episode_steps: int | None = None,
        **env_kwargs: Any,
    ):
        if int(num_envs) < 1:
            raise InvalidConfig(f"num_envs must be >= 1, got {num_envs}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            valid = ", ".join(m.value for m in AutoresetMode)
            raise InvalidConfig(
                f"autoreset_mode {autoreset_mode!r} is not valid; valid choices: {valid}"
            ) from None
        if max_episode_steps is not None and int(max_episode_steps) < 1:
            raise InvalidConfig(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        self.num_envs = int(num_envs)
        self.threads = default_threads(self.num_envs) if threads is None else int(threads)
        if self.threads < 1:
            raise InvalidConfig(f"threads must be >= 1, got {threads}")
        self.autoreset_mode = mode
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self._env_kwargs = dict(env_kwargs)
        self.envs = make_robots([self._env_kwargs] * self.num_envs, self.threads)
        self._setup()

    def _setup(self) -> None:
        """Spaces, buffers and the pool (also after unpickling)."""
        env0 = self.envs[0]
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.single_observation_space = env0.observation_space
        self.single_action_space = env0.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_structure = env0.observation_structure
        self.render_mode = None
        self._groups = list(self.single_observation_space.spaces)
        self._limit = float(self.single_action_space.high[0])
        n = self.num_envs
        self._elapsed = np.zeros(n, np.int64)
        self._ended = np.zeros(n, bool)  # NEXT_STEP: the robot resets at its next step
        self._chunks = [list(range(k, n, self.threads)) for k in range(min(self.threads, n))]
        tm = env0.term_manager
        self._rc, self._tc = tm.rc, tm.tc
        self._fused = tm.fused  # the default terms: batched managers
        # the step kernel writes the observation: each robot writes its rows of the batch's arrays
        self._rows = self._fused and env0._obs_kernel_group is not None
        self._dims = {g: self.single_observation_space[g].shape[0] for g in self._groups}
        # the default MDP: each worker runs its robots' whole MDP (MeshMimicEnv._mdp_step) right
        # after their physics, into the batch's rows; the robots' quantities are rows of _q
        self._mdp = self._rows and env0._fused_step is not None
        if self._mdp:
            self._q = np.stack([env._q for env in self.envs])  # (N, 14), the current values
            for i, env in enumerate(self.envs):
                env._q = self._q[i]
            self._values = np.zeros((n, 9))
            self._hits = np.zeros((n, 4), np.bool_)
            self._rewards = np.zeros(n)
            self._policy_group, self._critic_group = env0._fused_groups
        self._step_obs: list = [None] * n
        # the compiled robot step (envs/robot_step.py): each worker steps its robots in one call
        # per model it holds (one; one per scene for several scenes, train/multiclip.py)
        self._ptr = self._chunk_groups = None
        if self._mdp and all(e._compiled is not None for e in self.envs):
            groups = self._compiled_groups()
            if groups is not None:
                self._chunk_groups = groups
                self._ptr = np.concatenate([e._compiled[0] for e in self.envs])  # (N, P)
                self._frames = np.zeros(n, np.int64)
                self._compiled_rngs: list = [None] * n
                self._rng_keep: list = [None] * n
                self._noise = env0._fused_step[5] is not None
                for i, env in enumerate(self.envs):
                    env._batch_index = i
        # the calling thread steps the first chunk itself: one thread hand-off less per phase
        k = len(self._chunks)
        self._pool = ThreadPoolExecutor(k - 1) if k > 1 else None

    # ---------------------------------------------------------------- the batch
    def check_actions(self, actions) -> np.ndarray:
        """``actions`` as a new float64 ``(N, 29)`` array clipped to the action space.

        Raises:
            InvalidAction: wrong shape or dtype, or a non-finite value (nothing changes)."""
        a = np.asarray(actions)
        shape = (self.num_envs, self.single_action_space.shape[0])
        if a.shape != shape:
            raise InvalidAction(f"actions have shape {a.shape}, expected {shape} (num_envs, 29)")
        if a.dtype.kind not in "fiu":
            raise InvalidAction(f"actions have dtype {a.dtype}, expected a float or integer type")
        a = a.astype(np.float64)  # a copy the robots keep
        if a.min() >= -self._limit and a.max() <= self._limit:  # the common case; False for NaN
            return a
        finite = np.isfinite(a)
        if not finite.all():
            bad = sorted(set(np.nonzero(~finite)[0].tolist()))
            raise InvalidAction(f"actions have non-finite values for robots {bad}")
        return np.clip(a, -self._limit, self._limit, out=a)

    def _run_parts(self, func, parts: list) -> list:
        """``[func(part) for part in parts]``, part ``j`` on worker ``j``: the first in the calling
        thread, the others on the pool, all at once (part ``j`` must hold robots of worker ``j``
        only, the robots of its model)."""
        if self._pool is None or len(parts) < 2:
            return [func(part) for part in parts]
        futures = [self._pool.submit(func, part) for part in parts[1:]]
        try:
            first = func(parts[0])
        except BaseException:
            wait(futures)  # the other workers' robots finish before the error leaves
            raise
        return [first, *(f.result() for f in futures)]

    def _map(self, func, *args) -> list:
        """``[func(i, *args) for i in range(N)]``, the robots split over the workers."""

        def run(chunk):
            return [(i, func(i, *args)) for i in chunk]

        out: list = [None] * self.num_envs
        for part in self._run_parts(run, self._chunks):
            for i, value in part:
                out[i] = value
        return out

    def _physics(self, chunk: list[int], actions: np.ndarray, batch: dict | None) -> None:
        """The simulation half of a step (``MeshMimicEnv._step_physics``: control, physics, the
        step kernel) of the robots of ``chunk`` that do not reset at this step; one worker's
        share, mostly in MuJoCo and the kernel, which release the GIL. The observation too,
        overlapping the other workers' physics: into robot ``i``'s rows of ``batch`` (group ->
        ``(N, n)``) when given."""
        envs, ended, obs = self.envs, self._ended, self._step_obs
        if self._ptr is not None:
            self._physics_compiled(chunk, actions, batch)
            return
        if self._mdp:
            policy, critic = batch[self._policy_group], batch[self._critic_group]
            values, hits, rewards = self._values, self._hits, self._rewards
            for i in chunk:
                if not ended[i]:
                    env = envs[i]
                    env._physics_half(actions[i])
                    rewards[i] = env._mdp_step(critic[i], policy[i], values[i], hits[i])
            return
        for i in chunk:
            if not ended[i]:
                env = envs[i]
                env._step_physics(actions[i])
                if batch is not None:
                    env._observe_rows({g: b[i] for g, b in batch.items()})
                elif self._fused:
                    obs[i] = env._observe()

    def _compiled_groups(self) -> dict[int, list] | None:
        """Per chunk (keyed by its first robot), its robots grouped by the model they step on:
        ``[(shared arguments, slot, robots)]``; None when two robots of one model differ in the
        compiled step's shared arguments (``robot_step.same_shared``)."""
        out = {}
        for chunk in self._chunks:
            groups: dict[int, tuple] = {}
            for i in chunk:
                env = self.envs[i]
                group = groups.get(id(env._slot))
                if group is None:
                    groups[id(env._slot)] = (env._compiled[1], env._slot, [i])
                elif robot_step.same_shared(group[0], env._compiled[1]):
                    group[2].append(i)
                else:
                    return None
            out[chunk[0]] = list(groups.values())
        return out

    def _physics_compiled(self, chunk: list[int], actions: np.ndarray, batch: dict) -> None:
        """:meth:`_physics` by the compiled robot step (``envs/robot_step.py``): the chunk's
        robots in one call (physics and MDP, no GIL), those with a push due first through the
        Python path (the push draws from the robot's NumPy generator)."""
        envs, ended, ptr, frames = self.envs, self._ended, self._ptr, self._frames
        policy, critic = batch[self._policy_group], batch[self._critic_group]
        values, hits, rewards = self._values, self._hits, self._rewards
        rngs = self._compiled_rngs
        for shared, slot, robots in self._chunk_groups[chunk[0]]:
            run = []
            for i in robots:
                if ended[i]:
                    continue
                env = envs[i]
                if env.data.time >= env.randomizer.next_push_time:  # the Python path
                    env._physics_half(actions[i])
                    rewards[i] = env._mdp_step(critic[i], policy[i], values[i], hits[i])
                    continue
                if self._noise:
                    rng = env.np_random
                    if rng is not rngs[i]:  # a seeded reset made a new generator
                        nxt, state, keep = fused.rng_pointers(rng)
                        ptr[i, robot_step.RNG_COLUMNS] = nxt, state
                        rngs[i], self._rng_keep[i] = rng, keep
                frames[i] = env.frame
                run.append(i)
            if not run:
                continue
            owner = getattr(slot.owner, "_batch_index", -1)  # the robot the model holds, or -1
            if not 0 <= owner < self.num_envs or envs[owner] is not slot.owner:
                owner = -1
            owner = robot_step.step_robots(
                np.array(run, np.int64),
                ptr,
                frames,
                owner,
                0.0,  # checked actions (check_actions)
                actions,
                *shared,
                self._q,
                values,
                hits,
                rewards,
                critic,
                policy,
            )
            slot.owner = envs[owner]
            for i in run:
                envs[i].frame = int(frames[i])

    def _reset_chunk(self, chunk: list[int]) -> list:
        return [(i, self.envs[i].reset()) for i in chunk]

    def _reset_robots(self, robots: list[int]) -> dict[int, tuple]:
        """``{i: robot i's reset() (obs, info)}``, the robots split over the pool's workers."""
        if self._pool is None or len(robots) < 2:
            return {i: self.envs[i].reset() for i in robots}
        k = len(self._chunks)  # robot i on worker i % k, the worker of its model
        parts = self._run_parts(
            self._reset_chunk, [[i for i in robots if i % k == j] for j in range(k)]
        )
        return {i: out for part in parts for i, out in part}

    def step_robots(self, actions, *, same_step: bool = False):
        """One step of every robot: ``(obs, rewards (N,), terminated (N,), truncated (N,),
        infos, finals)`` with ``obs`` the batched Dict, ``infos`` each robot's info dict and
        ``finals[i]`` the ``(obs, info)`` of an episode that ended (``same_step=True``: reset in
        the same step) or None. The list form is what SB3's ``VecEnv`` wants
        (``train/train.py``); :meth:`step` turns the same step into Gymnasium's vector form
        without the per-robot dicts (:meth:`_step_batch`)."""
        obs, rewards, terminated, truncated, parts, finals = self._step_batch(actions, same_step)
        return obs, rewards, terminated, truncated, self._info_dicts(parts), finals

    def _step_batch(self, actions, same_step: bool):
        """:meth:`step_robots` with the infos of the default MDP's stepped robots left as arrays:
        ``parts = (infos, mdp)``, ``infos`` the dicts of the other robots (None for those),
        ``mdp`` None or ``(stepped, frames, values (M, 9), errors (M, 8), hits (M, 4))``.

        Three phases: the robots' steps on the thread pool (the default MDP: each worker's
        chunk in one compiled call, ``envs/robot_step.py``, GIL released); the flags of all
        robots at once on the calling thread; the resets of the robots that reset at this step,
        on the pool."""
        acts = self.check_actions(actions)
        n, envs = self.num_envs, self.envs
        pending = np.flatnonzero(self._ended).tolist()  # NEXT_STEP: these reset instead
        batch = (  # fresh arrays each step: callers keep the observations they get
            {g: np.empty((n, k), np.float32) for g, k in self._dims.items()} if self._rows else None
        )
        self._run_parts(lambda chunk: self._physics(chunk, acts, batch), self._chunks)
        stepped = [i for i in range(n) if not self._ended[i]] if pending else list(range(n))
        rewards = np.zeros(n)
        terminated = np.zeros(n, bool)
        truncated = np.zeros(n, bool)
        obs_list: list = [None] * n
        infos: list = [None] * n
        finals: list = [None] * n
        mdp = None
        if stepped and self._mdp:
            # the workers ran each robot's rewards and terminations (robot_step / _mdp_step)
            rows = slice(None) if len(stepped) == n else stepped  # all robots: no fancy index
            hits = self._hits[rows]
            term = hits[:, 0] | hits[:, 1] | hits[:, 2]  # TermManager.record, for all robots
            terminated[rows] = term
            truncated[rows] = hits[:, 3] & ~term
            frames = [envs[i].frame for i in stepped]
            for k in np.flatnonzero(term | hits[:, 3]).tolist():  # ended: the start sampler
                envs[stepped[k]].sampler.record(frames[k], failed=bool(term[k]))
            rewards[rows] = self._rewards[rows]
            values, errors = self._values[rows], self._q[rows, :8]
            if type(rows) is slice:  # views of the batch's buffers: the step's own copies
                values, errors, hits = values.copy(), errors.copy(), hits.copy()
            mdp = (stepped, frames, values, errors, hits)
        elif stepped and self._fused:
            q = np.array([envs[i].step_quantities for i in stepped])  # (M, 14)
            at_end = np.array([envs[i].frame >= envs[i]._last_frame for i in stepped])
            values, reward, hits = fused.batch_default_terms(q, at_end, self._rc, self._tc)
            errors = q[:, :8].tolist()  # the eight tracking errors (env.errors' order)
            for i, vals, errs, hit, r in zip(
                stepped, values.tolist(), errors, hits.tolist(), reward.tolist(), strict=True
            ):
                env = envs[i]
                tm = env.term_manager
                terminated[i], truncated[i] = tm.record(env, hit)
                infos[i] = dict(zip(tm.info_keys, [env.frame, *vals, *errs, *hit], strict=True))
                if batch is None:
                    obs_list[i] = self._step_obs[i]
                rewards[i] = r
        else:  # another config: each robot's term loop
            for i in stepped:
                ob, rewards[i], terminated[i], truncated[i], infos[i] = envs[i]._evaluate()
                obs_list[i] = ob
        self._elapsed[stepped] += 1
        limit = self.max_episode_steps
        if limit is not None:
            over = (self._elapsed >= limit) & ~terminated
            over[pending] = False
            truncated |= over
        done = terminated | truncated
        resets = list(pending)
        ended = np.flatnonzero(done).tolist() if done.any() else []
        if ended and same_step:
            dicts = self._info_dicts((infos, mdp), ended)
        for i in ended:
            if same_step:
                last = obs_list[i] if batch is None else {g: b[i].copy() for g, b in batch.items()}
                finals[i] = (last, dicts[i])
                resets.append(i)
            elif self.autoreset_mode == AutoresetMode.NEXT_STEP:
                self._ended[i] = True
        for i, (ob, info) in self._reset_robots(resets).items():
            if i in pending:  # the NEXT_STEP reset of an ended episode: reward 0, no flags
                infos[i] = info
            obs_list[i] = ob
            if batch is not None:
                for g, b in batch.items():
                    b[i] = ob[g]
            self._elapsed[i], self._ended[i] = 0, False
        obs = batch or {g: np.stack([o[g] for o in obs_list]) for g in self._groups}
        return obs, rewards, terminated, truncated, (infos, mdp), finals

    # ---------------------------------------------------------------- Gymnasium API
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        """Reset every robot (or those of ``options["reset_mask"]``); ``seed`` an int (robot
        ``i`` gets ``seed + i``, as Gymnasium's vector envs) or one seed per robot."""
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        n = self.num_envs
        if seed is None or isinstance(seed, (int, np.integer)):
            seeds = [None if seed is None else int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise InvalidConfig(f"reset got {len(seeds)} seeds for {n} envs")
        if mask is None:
            mask = np.ones(n, bool)
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (n,):
            raise InvalidConfig(f"reset_mask has shape {mask.shape}, expected ({n},)")
        if seed is not None and isinstance(seed, (int, np.integer)):
            self._np_random_seed = int(seed)

        def reset_one(i: int):
            if not mask[i]:
                return None
            out = self.envs[i].reset(seed=seeds[i], options=options or None)
            self._ended[i], self._elapsed[i] = False, 0
            return out

        res = self._map(reset_one)
        obs = {
            g: np.stack(
                [
                    r[0][g] if r is not None else env.observe()[g]
                    for r, env in zip(res, self.envs, strict=True)
                ]
            )
            for g in self._groups
        }
        return obs, self._vector_info([r[1] if r is not None else None for r in res])

    def step(self, actions):
        """One step of every robot with Gymnasium's vector autoreset (module docstring)."""
        same = self.autoreset_mode == AutoresetMode.SAME_STEP
        obs, rewards, terminated, truncated, parts, finals = self._step_batch(actions, same)
        info = self._vector_info_parts(parts)
        if same and any(f is not None for f in finals):
            ended = np.array([f is not None for f in finals])
            final_obs = np.empty(self.num_envs, dtype=object)
            final_info = np.empty(self.num_envs, dtype=object)
            for i, f in enumerate(finals):
                if f is not None:
                    final_obs[i], final_info[i] = f
            info.update(final_obs=final_obs, _final_obs=ended, final_info=final_info)
            info["_final_info"] = ended
        return obs, rewards, terminated, truncated, info

    def call(self, name: str, *args, **kwargs) -> tuple:
        """``getattr(env, name)(*args, **kwargs)`` (or the attribute) of every robot."""
        out = []
        for env in self.envs:
            attr = getattr(env, name)
            out.append(attr(*args, **kwargs) if callable(attr) else attr)
        return tuple(out)

    def get_attr(self, name: str) -> tuple:
        return tuple(getattr(env, name) for env in self.envs)

    def set_attr(self, name: str, values) -> None:
        if not isinstance(values, (list, tuple)):
            values = [values] * self.num_envs
        for env, v in zip(self.envs, values, strict=True):
            setattr(env, name, v)

    def close_extras(self, **kwargs: Any) -> None:
        if getattr(self, "_pool", None) is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        for env in getattr(self, "envs", ()):
            env.close()

    # ---------------------------------------------------------------- pickle, deepcopy
    def __getstate__(self) -> dict[str, Any]:
        """The robots' states (``MeshMimicEnv.__getstate__``: constructor arguments and full
        state) and the batch's own counters; the robots are rebuilt over shared models
        (:func:`make_robots`) and the pool anew."""
        keep = ("num_envs", "threads", "autoreset_mode", "max_episode_steps", "_env_kwargs")
        return {
            **{k: self.__dict__[k] for k in keep},
            "robots": [env.__getstate__() for env in self.envs],
            "elapsed": self._elapsed.copy(),
            "ended": self._ended.copy(),
            "extra": {k: v for k, v in self.__dict__.items() if k in ("spec", "_np_random_seed")},
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        for k in ("num_envs", "threads", "autoreset_mode", "max_episode_steps", "_env_kwargs"):
            setattr(self, k, state[k])
        robots = state["robots"]
        self.envs = make_robots([r["init"] for r in robots], self.threads)
        for env, robot in zip(self.envs, robots, strict=True):
            env._restore(robot)
        self.closed = False
        self._setup()
        self._elapsed[:], self._ended[:] = state["elapsed"], state["ended"]
        self.__dict__.update(state["extra"])
