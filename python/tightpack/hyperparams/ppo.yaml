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

# The primitive-level ids: one env step is a whole pick, carry and placement
# (or topple, or correction) through the scripted primitives, about 0.1 s of
# CPU in a release build, and an episode is one placement per object (9 soap
# bars: 9-20 steps). So: few, short-horizon steps per update, a small net.
tightpack/PackPlace-v0:
  n_envs: 8
  total_timesteps: 50000
  env_kwargs:
    image_size: 64
  policy: MultiInputPolicy
  model:
    n_steps: 64           # 8 envs x 64 = 512 steps (about 40 episodes) per update
    batch_size: 128
    n_epochs: 10
    learning_rate: 3.0e-4
    gamma: 0.95
    gae_lambda: 0.95
    ent_coef: 0.0
    clip_range: 0.2
  policy_kwargs:
    net_arch: [128, 128]
  normalize:
    norm_obs: true
    norm_reward: false
    clip_obs: 10.0

tightpack/PackPrimitive-v1:
  n_envs: 8
  total_timesteps: 100000
  env_kwargs:
    image_size: 64
  policy: MultiInputPolicy
  model:
    n_steps: 128          # more steps per update: several decisions per placement
    batch_size: 256
    n_epochs: 10
    learning_rate: 3.0e-4
    gamma: 0.97
    gae_lambda: 0.95
    ent_coef: 0.01        # keep exploring the candidate choice
    clip_range: 0.2
  policy_kwargs:
    net_arch: [128, 128]
  normalize:
    norm_obs: true
    norm_reward: false
    clip_obs: 10.0

tightpack/PackResidual-v0:
  n_envs: 8
  total_timesteps: 50000
  env_kwargs:
    image_size: 64
  policy: MultiInputPolicy
  model:
    n_steps: 64
    batch_size: 128
    n_epochs: 10
    learning_rate: 1.0e-4 # a residual on a working plan: small steps
    gamma: 0.95
    gae_lambda: 0.95
    ent_coef: 0.0
    clip_range: 0.1
  policy_kwargs:
    net_arch: [128, 128]
    log_std_init: -1.0    # start near the zero residual (= V1)
  normalize:
    norm_obs: true
    norm_reward: false
    clip_obs: 10.0
