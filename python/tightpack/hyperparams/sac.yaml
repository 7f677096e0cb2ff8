# SAC hyperparameters per environment id (tightpack train --algo sac).
# Same keys as ppo.yaml; model holds SAC constructor arguments.

tightpack/PackMotion-v0:
  n_envs: 8
  total_timesteps: 1000000
  env_kwargs:
    image_size: 64
  policy: MultiInputPolicy
  model:
    buffer_size: 200000   # 64x64x2 uint8 images: about 1.7 GB for obs + next obs
    learning_starts: 5000
    batch_size: 256
    learning_rate: 3.0e-4
    gamma: 0.99
    tau: 0.005
    train_freq: 1
    gradient_steps: 1
    ent_coef: auto
  policy_kwargs:
    net_arch: [256, 256]

# The primitive-level ids (one step = one placement or primitive, about 0.1 s
# of CPU): a small replay buffer fills slowly, so learning starts early.
tightpack/PackPlace-v0:
  n_envs: 4
  total_timesteps: 30000
  env_kwargs:
    image_size: 64
  policy: MultiInputPolicy
  model:
    buffer_size: 30000
    learning_starts: 500
    batch_size: 128
    learning_rate: 3.0e-4
    gamma: 0.95
    tau: 0.005
    train_freq: 1
    gradient_steps: 1
    ent_coef: auto
  policy_kwargs:
    net_arch: [128, 128]

tightpack/PackPrimitive-v1:
  n_envs: 4
  total_timesteps: 50000
  env_kwargs:
    image_size: 64
  policy: MultiInputPolicy
  model:
    buffer_size: 50000
    learning_starts: 1000
    batch_size: 128
    learning_rate: 3.0e-4
    gamma: 0.97
    tau: 0.005
    train_freq: 1
    gradient_steps: 1
    ent_coef: auto
  policy_kwargs:
    net_arch: [128, 128]

tightpack/PackResidual-v0:
  n_envs: 4
  total_timesteps: 30000
  env_kwargs:
    image_size: 64
  policy: MultiInputPolicy
  model:
    buffer_size: 30000
    learning_starts: 500
    batch_size: 128
    learning_rate: 1.0e-4
    gamma: 0.95
    tau: 0.005
    train_freq: 1
    gradient_steps: 1
    ent_coef: 0.01        # a fixed small entropy keeps the residual near zero
  policy_kwargs:
    net_arch: [128, 128]
