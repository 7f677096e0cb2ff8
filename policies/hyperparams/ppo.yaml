# PPO hyperparameters per environment id (tightpack train --algo ppo).
# Keys: n_envs, total_timesteps, env_kwargs (env options), policy,
# model (PPO constructor arguments), policy_kwargs, normalize (VecNormalize
# arguments; image keys are never normalized).

tightpack/PackMotion-v0:
  n_envs: 16
  total_timesteps: 2000000
  env_kwargs:
    image_size: 64
  policy: MultiInputPolicy
  model:
    n_steps: 256          # 16 envs x 256 = 4096 steps per update
    batch_size: 512
    n_epochs: 5
    learning_rate: 3.0e-4
    gamma: 0.99
    gae_lambda: 0.95
    ent_coef: 0.005
    clip_range: 0.2
  policy_kwargs:
    net_arch: [256, 256]
  normalize:
    norm_obs: true
    norm_reward: true
    clip_obs: 10.0
