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
