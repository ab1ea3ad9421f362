"""How far one PPO update moves the policy (issue 16: why the KL-adaptive rate sits at its floor).

Fine-tunes the committed Walk1 bundle (``--init-bundle``, residual actions, the gentle distribution,
``-NoStateEst``) for a few updates and prints, per update, one JSON line: the rate it started
with (``lr``) and ended with (``lr_end``, after the per-minibatch KL rule), SB3's logged
``train/approx_kl`` (the mean over the last epoch's minibatches), the exact Gaussian KL of the
policy from the rollout's over the whole rollout after the first and the last gradient step
(``kl_first``, ``kl_last``), the largest difference between the log-probabilities of the stored
actions recomputed at update time and those the collection stored (0: nothing, such as the
observation normalisation, changes between the two), the action std and the critic's explained
variance.

    OMP_NUM_THREADS=1 python benchmarks/train_kl.py --lr 1e-5 --log-std -1.2 --updates 6 \\
        --out /tmp/kl_check
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--lr", type=float, default=1e-5, help="initial learning rate")
    p.add_argument("--log-std", type=float, default=-1.2, help="ppo.log_std_init")
    p.add_argument("--updates", type=int, default=6)
    p.add_argument("--desired-kl", type=float, default=0.01)
    p.add_argument("--bundle", default="assets/policies/walk1-nostateest")
    p.add_argument("--scene", default="Walk1")
    p.add_argument("--out", required=True, help="run folder (outside the worktree)")
    args = p.parse_args(argv)

    import torch as th

    from meshmimic_envs.train import cli as tcli
    from meshmimic_envs.train.train import _callbacks, _logger, build_model, load_init
    from meshmimic_envs.train.vec import make_vec_env
    from meshmimic_envs.train.warmstart import init_from_bundle

    out = Path(args.out)
    ap = argparse.ArgumentParser()
    tcli.register(ap.add_subparsers(dest="cmd"))
    sets = {
        "env_kwargs.gentle": "true",
        "env_kwargs.action_offset": "reference",
        "ppo.learning_rate": args.lr,
        "ppo.desired_kl": args.desired_kl,
        "ppo.target_kl": "null",
        "ppo.ent_coef": 0.0,
        "norm_reward": "true",
        "ppo.log_std_init": args.log_std,
    }
    train_args = ["train", "--scene", args.scene, "--no-state-est", "--out", str(out)]
    for k, v in sets.items():
        train_args += ["--set", f"{k}={v}"]
    ns = ap.parse_args([*train_args, "--no-video", "--eval-episodes", "0", "--no-tensorboard"])
    cfg = tcli._train_cfg(ns, out=str(out), init=None, scenes=ns.scene)
    cfg.init = str(init_from_bundle(args.bundle, cfg, out / "warm_start"))
    venv = make_vec_env(cfg, out)
    model = build_model(cfg, venv)
    load_init(model, venv, cfg)
    model.set_logger(_logger(out, False))
    policy = model.policy
    train = model.train

    def kl_from(mu0, sd0, obs) -> float:
        with th.no_grad():
            d = policy.get_distribution(obs).distribution
            mu, sd = d.mean, d.stddev
            kl = th.log(sd / sd0) + (sd0**2 + (mu0 - mu) ** 2) / (2 * sd**2) - 0.5
        return float(kl.sum(-1).mean())

    def measured_train():
        buf = model.rollout_buffer
        obs = {k: th.as_tensor(v.reshape(-1, *v.shape[2:])) for k, v in buf.observations.items()}
        acts = th.as_tensor(buf.actions.reshape(-1, buf.actions.shape[-1]))
        with th.no_grad():
            d0 = policy.get_distribution(obs)
            mu0, sd0 = d0.distribution.mean.clone(), d0.distribution.stddev.clone()
            stored = th.as_tensor(buf.log_probs.reshape(-1))
            mismatch = float((d0.log_prob(acts) - stored).abs().max())
        kls: list[float] = []
        step = policy.optimizer.step

        def measured_step(*a, **k):
            r = step(*a, **k)
            kls.append(kl_from(mu0, sd0, obs))
            return r

        policy.optimizer.step = measured_step
        lr = model.lr_schedule(1.0)
        try:
            train()
        finally:
            del policy.optimizer.step
        log = model.logger.name_to_value
        print(
            json.dumps(
                {
                    "lr": lr,
                    "lr_end": log.get("train/learning_rate_end"),
                    "approx_kl_logged": float(log["train/approx_kl"]),
                    "kl_minibatch_mean": log.get("train/kl_minibatch_mean"),
                    "kl_first": round(kls[0], 5),
                    "kl_last": round(kls[-1], 5),
                    "logprob_mismatch_max": mismatch,
                    "std": float(th.exp(policy.log_std.detach()).mean()),
                    "explained_variance": float(log["train/explained_variance"]),
                }
            ),
            flush=True,
        )

    model.train = measured_train
    steps = args.updates * cfg.ppo.n_steps * cfg.num_envs
    model.learn(total_timesteps=steps, callback=_callbacks(cfg, out), log_interval=1)
    venv.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
