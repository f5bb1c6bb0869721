# BeatingHeart-v2 learning experiments, round two (README, 'Learning the heart task'): the hyperparameters
# (configs/agents format) and env kwargs of each run; train with
#   surg-envs train --env SurgEnvs/BeatingHeart-v2 --algo <algo> --config <a file holding one row> \
#       --env-kwargs '<env_kwargs as JSON>' --seed 0
E1:
  algo: ppo
  seed: 0
  env_kwargs:
    action_mode: twist
    max_linear_velocity: 0.1
    max_angular_velocity: 1.0
    offset_curriculum_episodes: 15
  hyperparameters:
    batch_size: 256
    clip_range: 0.2
    ent_coef: 0.0
    gae_lambda: 0.9
    gamma: 0.95
    learning_rate: 0.0003
    n_envs: 4
    n_epochs: 10
    n_steps: 256
    n_timesteps: 100000.0
    normalize:
      gamma: 0.95
      norm_obs: true
      norm_reward: true
    policy: MlpPolicy
    policy_kwargs: dict(log_std_init=-2.0, net_arch=[128, 128])
E2:
  algo: ppo
  seed: 0
  env_kwargs:
    action_mode: twist
    max_linear_velocity: 0.1
    max_angular_velocity: 1.0
    offset_curriculum_episodes: 15
  hyperparameters:
    batch_size: 256
    clip_range: 0.2
    ent_coef: 0.0
    gae_lambda: 0.95
    gamma: 0.98
    learning_rate: 0.0003
    n_envs: 4
    n_epochs: 10
    n_steps: 256
    n_timesteps: 100000.0
    normalize:
      gamma: 0.98
      norm_obs: true
      norm_reward: true
    policy: MlpPolicy
    policy_kwargs: dict(log_std_init=-2.0, net_arch=[128, 128])
E3:
  algo: ppo
  seed: 0
  env_kwargs:
    action_mode: twist
    max_linear_velocity: 0.1
    max_angular_velocity: 1.0
    offset_curriculum_episodes: 15
  hyperparameters:
    n_timesteps: 100000
    policy: MlpPolicy
    normalize:
      norm_obs: true
      norm_reward: true
      gamma: 0.95
    n_envs: 4
    n_steps: 256
    batch_size: 256
    n_epochs: 10
    gamma: 0.95
    gae_lambda: 0.9
    learning_rate: 0.001
    ent_coef: 0.0
    clip_range: 0.2
    policy_kwargs: 'dict(log_std_init=-2.0, net_arch={''pi'': [], ''vf'': [128, 128]})'
E9:
  algo: ppo
  seed: 0
  env_kwargs:
    action_mode: origin_twist
    max_linear_velocity: 0.1
    max_angular_velocity: 1.0
    offset_curriculum_episodes: 15
  hyperparameters:
    n_timesteps: 60000
    policy: MlpPolicy
    normalize:
      norm_obs: true
      norm_reward: true
      gamma: 0.95
    n_envs: 4
    n_steps: 256
    batch_size: 256
    n_epochs: 10
    gamma: 0.95
    gae_lambda: 0.9
    learning_rate: 0.001
    ent_coef: 0.0
    clip_range: 0.2
    use_sde: true
    sde_sample_freq: 16
    policy_kwargs: 'dict(log_std_init=-3.5, net_arch={''pi'': [], ''vf'': [128, 128]})'
R1:
  algo: ppo
  seed: 0
  env_kwargs:
    action_mode: origin_twist
    max_linear_velocity: 0.1
    max_angular_velocity: 1.0
    obs_mode: relative
    offset_curriculum_episodes: 15
  hyperparameters:
    n_timesteps: 300000
    policy: MlpPolicy
    normalize:
      norm_obs: true
      norm_reward: true
      gamma: 0.95
    n_envs: 4
    n_steps: 512
    batch_size: 256
    n_epochs: 10
    gamma: 0.95
    gae_lambda: 0.9
    learning_rate: 0.0003
    ent_coef: 0.0
    clip_range: 0.2
    policy_kwargs: 'dict(log_std_init=-2.0, net_arch={''pi'': [], ''vf'': [128, 128]})'
R2:
  algo: ppo
  seed: 0
  env_kwargs:
    action_mode: origin_twist
    max_linear_velocity: 0.1
    max_angular_velocity: 1.0
    obs_mode: relative
    offset_curriculum_episodes: 15
  hyperparameters:
    n_timesteps: 300000
    policy: MlpPolicy
    normalize:
      norm_obs: true
      norm_reward: true
      gamma: 0.95
    n_envs: 4
    n_steps: 512
    batch_size: 256
    n_epochs: 10
    gamma: 0.95
    gae_lambda: 0.9
    learning_rate: 0.0003
    ent_coef: 0.0
    clip_range: 0.2
    policy_kwargs: dict(log_std_init=-2.0, net_arch=[64, 64])
R3:
  algo: ppo
  seed: 0
  env_kwargs:
    action_mode: origin_twist
    max_linear_velocity: 0.1
    max_angular_velocity: 1.0
    obs_mode: relative
    offset_curriculum_episodes: 15
  hyperparameters:
    n_timesteps: 300000
    policy: MlpPolicy
    normalize:
      norm_obs: true
      norm_reward: true
      gamma: 0.95
    n_envs: 4
    n_steps: 512
    batch_size: 256
    n_epochs: 10
    gamma: 0.95
    gae_lambda: 0.9
    learning_rate: 0.0003
    ent_coef: 0.0
    clip_range: 0.2
    policy_kwargs: 'dict(log_std_init=-1.0, net_arch={''pi'': [], ''vf'': [128, 128]})'
R4:
  algo: ppo
  seed: 0
  env_kwargs:
    action_mode: origin_twist
    max_linear_velocity: 0.1
    max_angular_velocity: 1.0
    obs_mode: relative
    offset_curriculum_episodes: 15
  hyperparameters:
    n_timesteps: 300000
    policy: MlpPolicy
    normalize:
      norm_obs: true
      norm_reward: true
      gamma: 0.95
    n_envs: 4
    n_steps: 512
    batch_size: 256
    n_epochs: 10
    gamma: 0.95
    gae_lambda: 0.9
    learning_rate: 0.0003
    ent_coef: 0.0
    clip_range: 0.2
    policy_kwargs: 'dict(log_std_init=-0.5, net_arch={''pi'': [], ''vf'': [128, 128]})'
S1 (sac):
  algo: sac
  seed: 0
  env_kwargs:
    action_mode: origin_twist
    max_linear_velocity: 0.1
    max_angular_velocity: 1.0
    obs_mode: relative
    offset_curriculum_episodes: 15
  hyperparameters:
    n_timesteps: 150000
    policy: MlpPolicy
    normalize:
      norm_obs: true
      norm_reward: false
    learning_starts: 2000
    buffer_size: 200000
    batch_size: 256
    gamma: 0.95
    tau: 0.01
    learning_rate: 0.001
    train_freq: 1
    gradient_steps: 1
    ent_coef: auto_0.1
    policy_kwargs: dict(net_arch=[64, 64])
R5:
  algo: ppo
  seed: 0
  env_kwargs:
    action_mode: origin_twist
    max_linear_velocity: 0.1
    max_angular_velocity: 1.0
    obs_mode: relative
    respiration_scale: 0.2
    cardiac_scale: 0.2
    initial_offset_m: 0.001
    initial_offset_deg: 2.0
  hyperparameters:
    n_timesteps: 200000
    policy: MlpPolicy
    normalize:
      norm_obs: true
      norm_reward: true
      gamma: 0.95
    n_envs: 4
    n_steps: 512
    batch_size: 256
    n_epochs: 10
    gamma: 0.95
    gae_lambda: 0.9
    learning_rate: 0.0003
    ent_coef: 0.0
    clip_range: 0.2
    policy_kwargs: 'dict(log_std_init=-2.0, net_arch={''pi'': [], ''vf'': [128, 128]})'
RES (residual on duindam_sastry):
  algo: ppo
  seed: 0
  env_kwargs: {}
  residual:
    policy: duindam_sastry
    scale: 0.1
  hyperparameters:
    n_timesteps: 100000
    policy: MlpPolicy
    normalize:
      norm_obs: true
      norm_reward: true
      gamma: 0.95
    n_envs: 4
    n_steps: 512
    batch_size: 256
    n_epochs: 10
    gamma: 0.95
    gae_lambda: 0.9
    learning_rate: 0.0003
    ent_coef: 0.0
    clip_range: 0.2
    policy_kwargs: 'dict(log_std_init=-1.0, net_arch={''pi'': [], ''vf'': [128, 128]})'
  note: stopped at the 60k checkpoint, finished with --resume DIR --timesteps 60000
