"""Learning curve of a heart PPO run: each checkpoint evaluated (deterministic, the run's env kwargs, default
physiology, full start offsets) on episode seeds 0..E-1, RMS position (mm) / orientation (deg) as surg-envs
evaluate computes them (over the episode's steps); plus the training episodes' reward per step (Monitor)."""
import json, pickle, re, sys, time
from pathlib import Path
import numpy as np, gymnasium as gym, torch
import surg_envs
from stable_baselines3 import PPO
from agents.train import learning_curve
torch.set_num_threads(1)
run = Path(sys.argv[1]); n_ep = int(sys.argv[2]); out = sys.argv[3]
rj = json.loads((run / "run.json").read_text())
kw = {**rj["env_kwargs"], **rj.get("eval_env_kwargs", {})}
def rollout(act, seed):
    env = gym.make(rj["env_id"], **kw); obs, _ = env.reset(seed=seed); pe, oe = [], []
    while True:
        obs, r, te, tr, info = env.step(act(obs))
        pe.append(info["position_error_mm"]); oe.append(info["orientation_error_deg"])
        if te or tr: break
    env.close()
    return float(np.sqrt(np.mean(np.square(pe)))), float(np.sqrt(np.mean(np.square(oe)))), info["termination_reason"]
rows = []
ck = sorted(run.glob("checkpoints/rl_model_*_steps.zip"), key=lambda p: int(re.findall(r"_(\d+)_steps", p.name)[0]))
targets = [(int(re.findall(r"_(\d+)_steps", p.name)[0]), p, p.with_name(p.name.replace("rl_model_", "rl_model_vecnormalize_").replace(".zip", ".pkl"))) for p in ck]
if (run / "final_model.zip").exists():
    targets.append((rj["timesteps_done"], run / "final_model.zip", run / "vecnormalize.pkl"))
for steps, mp, vp in targets:
    if any(r["steps"] == steps for r in rows): continue
    model = PPO.load(str(mp), device="cpu"); vn = pickle.load(open(vp, "rb"))
    act = lambda o: model.predict(vn.normalize_obs(o[None].astype(np.float32)), deterministic=True)[0][0]
    ev = [rollout(act, s) for s in range(n_ep)]
    rows.append(dict(steps=steps, model=mp.name, rms_position_mm=[e[0] for e in ev], rms_orientation_deg=[e[1] for e in ev],
                     reasons=[e[2] for e in ev]))
    print(steps, np.round(np.mean([e[0] for e in ev]), 3), np.round(np.mean([e[1] for e in ev]), 3), [e[2] for e in ev], flush=True)
x, y = learning_curve(run)
lens = None
json.dump(dict(run_dir=str(run), env_id=rj["env_id"], env_kwargs=rj["env_kwargs"], wall_time_s=rj["wall_time_s"],
               timesteps_done=rj["timesteps_done"], eval_episode_seeds=list(range(n_ep)), checkpoints=rows,
               train_curve=dict(env_steps=x.tolist(), episode_return=y.tolist())), open(out, "w"), indent=1)
