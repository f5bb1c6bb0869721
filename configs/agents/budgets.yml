# Training budgets (env steps) for `surg-envs benchmark --budget small|full`.
# small: sized for a 2-core CPU without GPU, about 10 minutes per env-algo-seed run or less
#        (PPO ~1,000-1,300 env steps/s here; SAC and TD3 ~60-70 with one gradient step per env step, and 4x fewer
#        gradient steps with the trocar/clamping/suction rows' train_freq 8 / gradient_steps 2);
#        VesselClamping and CleaningSuction episodes are 15,000 steps, so their PPO budgets are 13-20 episodes
# full: the n_timesteps of configs/agents/<algo>.yml.
small:
  SurgEnvs/TrocarTeleop-v0: {ppo: 400000, sac: 30000, td3: 30000}
  SurgEnvs/TrocarTeleop-v1: {ppo: 400000, sac: 30000, td3: 30000}
  SurgEnvs/BeatingHeart-v0: {ppo: 300000, sac: 25000, td3: 25000}
  SurgEnvs/CleaningSuction-v0: {ppo: 200000, sac: 15000, td3: 15000}
  SurgEnvs/CleaningSuction-v1: &suction_small {ppo: 200000, sac: 15000, td3: 15000}
  SurgEnvs/CleaningSuction-v2: *suction_small
  SurgEnvs/BeatingHeart-v1: {ppo: 300000, sac: 25000, td3: 25000}
  # v2/v3 PPO rows train with the learnable interface of configs/agents/ppo.yml (README "Learning the heart task"):
  # heart_feedback's level at 100-200k steps, flat from 200k to 1M, so 200k is their small budget
  SurgEnvs/BeatingHeart-v2: {ppo: 200000, sac: 25000, td3: 25000}
  SurgEnvs/BeatingHeart-v3: {ppo: 200000, sac: 25000, td3: 25000}
  SurgEnvs/VesselClamping-v0: {ppo: 300000, sac: 20000, td3: 20000}
  SurgEnvs/VesselClamping-v1: &clamping_small {ppo: 300000, sac: 20000, td3: 20000}
  SurgEnvs/VesselClamping-v2: *clamping_small
