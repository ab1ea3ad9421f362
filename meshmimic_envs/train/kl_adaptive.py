"""rsl_rl's KL-adaptive learning rate (used by BeyondMimic) in SB3's PPO.

rsl_rl adapts the rate at every minibatch: before the minibatch's gradient step it measures the KL
of the current policy from the rollout's (the policy that collected the data) on that minibatch
and divides the rate by 1.5 when it is above twice ``desired_kl``, multiplies it by 1.5 when it is
below half of it (and above 0), within [1e-5, 1e-2]. The rate it ends an update with is where the
next one starts.

SB3 has no such schedule (only ``target_kl``'s early stop). Issue 16 first fed SB3's logged
``train/approx_kl`` to the rule once per update: the mean over the *last* epoch's minibatches,
i.e. about the KL after all 20 gradient steps of an update (5 epochs x 4 minibatches), and one
move of the rate per update, so a start rate that is too high ran a whole update before the first
cut (1e-3 on a warm-started actor: 2-5 nats in that update, measured). :class:`KLAdaptiveHook`
runs rsl_rl's rule where rsl_rl runs it. The KL itself was measured right (docs/training.md,
"Why the KL-adaptive rate sat at its floor"): with Adam every weight moves by about the rate
per step, the steps on one rollout add up, and on these networks one update at 1e-5 already
moves the policy by about twice ``desired_kl``, so either rule keeps the rate at its floor there.
"""

from __future__ import annotations

import numpy as np


class KLAdaptiveLR:
    """A learning-rate schedule that :class:`KLAdaptiveHook` adapts to the policy's KL change.

    rsl_rl's rule (used by BeyondMimic): ``lr /= 1.5`` if ``KL > 2 desired``, ``lr *= 1.5`` if
    ``KL < desired / 2``, clamped to ``[lr_min, lr_max]``. SB3 reads it through ``lr_schedule``.
    """

    def __init__(self, lr: float, desired_kl: float, lr_min: float = 1e-5, lr_max: float = 1e-2):
        self.lr, self.desired_kl, self.lr_min, self.lr_max = lr, desired_kl, lr_min, lr_max

    def __call__(self, progress_remaining: float) -> float:
        return self.lr

    def update(self, kl: float) -> float:
        """Adapt to a measured KL (nats); returns the new rate."""
        if kl > 2.0 * self.desired_kl:
            self.lr = max(self.lr_min, self.lr / 1.5)
        elif 0.0 < kl < 0.5 * self.desired_kl:
            self.lr = min(self.lr_max, self.lr * 1.5)
        return self.lr


class KLAdaptiveHook:
    """rsl_rl's per-minibatch rule inside SB3's ``PPO.train`` (see the module docstring).

    :meth:`install` wraps the model's ``rollout_buffer.get`` (to see each minibatch's
    ``old_log_prob``, the rollout policy's log-probabilities) and ``policy.evaluate_actions``
    (called on that minibatch right before its gradient step): from the two it takes SB3's KL
    estimate ``mean((r - 1) - log r)``, ``r = pi / pi_old`` (the KL of the current policy from the
    rollout's, as rsl_rl's analytic Gaussian KL), feeds :meth:`KLAdaptiveLR.update` and sets the
    optimiser's rate before the step. :meth:`uninstall` restores both. ``kls`` and ``lrs`` hold
    the figures of the update since :meth:`start_update` (one per minibatch);
    ``train/kl_minibatch_mean`` and ``train/learning_rate_end`` are logged.
    """

    def __init__(self, model):
        self.model = model
        self.kls: list[float] = []
        self.lrs: list[float] = []
        self._old_log_prob = None
        self._get = self._evaluate = None

    @property
    def schedule(self) -> KLAdaptiveLR:
        return self.model.learning_rate

    def install(self) -> None:
        import torch as th

        model, buffer, policy = self.model, self.model.rollout_buffer, self.model.policy
        self._get, self._evaluate = buffer.get, policy.evaluate_actions
        get, evaluate = self._get, self._evaluate

        def get_minibatches(batch_size=None):  # one call per epoch
            for data in get(batch_size):
                self._old_log_prob = data.old_log_prob
                yield data
            self._record()

        def evaluate_actions(*args, **kwargs):
            out = evaluate(*args, **kwargs)
            old = self._old_log_prob
            if old is not None and policy.training:
                with th.no_grad():
                    log_ratio = out[1].detach() - old
                    kl = float(th.mean(th.exp(log_ratio) - 1 - log_ratio))
                lr = self.schedule.update(kl)
                for group in model.policy.optimizer.param_groups:
                    group["lr"] = lr
                self.kls.append(kl)
                self.lrs.append(lr)
                self._old_log_prob = None
            return out

        buffer.get = get_minibatches
        policy.evaluate_actions = evaluate_actions

    def uninstall(self) -> None:
        if self._get is not None:
            del self.model.rollout_buffer.get
            del self.model.policy.evaluate_actions
            self._get = self._evaluate = None

    def start_update(self) -> None:
        """Forget the last update's figures (call before each update)."""
        self.kls, self.lrs = [], []

    def _record(self) -> None:  # after each epoch: the update's figures so far
        if self.kls:
            self.model.logger.record("train/kl_minibatch_mean", float(np.mean(self.kls)))
            self.model.logger.record("train/learning_rate_end", self.lrs[-1])
