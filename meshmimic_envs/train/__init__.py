"""Training and benchmarking on the MeshMimic tracking envs with stable-baselines3.

- :mod:`.config`: ``TrainCfg`` (one run), ``PretrainCfg`` (generic tracker then per-scene
  fine-tunes), ``BenchCfg`` (algorithms x scenes x seeds).
- :mod:`.policy`: asymmetric actor-critic policies (the actor reads ``policy``, the critic reads
  ``policy`` + ``critic``) for PPO, SAC, TD3 and TQC.
- :mod:`.multiclip`: one env that samples a scene (clip) per episode, for the generic tracker.
- :mod:`.train`: ``train(cfg) -> run dir`` (``model.zip``, ``vecnormalize.pkl``, ``config.json``,
  logs).
- :mod:`.evaluate`: ``evaluate(run_dir, episodes=K)`` (success rate, MPKPE, torso/end-effector
  errors).
- :mod:`.pretrain`, :mod:`.bench`: the paper's pre-train/fine-tune recipe and the RL benchmark.

Import the sub-modules directly; this package imports nothing heavy (no torch) on its own.
"""
