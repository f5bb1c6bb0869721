"""Quick PPO probe on the heart: prints deterministic eval RMS mm/deg every --eval-every steps."""
import argparse, json, time, sys
import numpy as np, gymnasium as gym, torch
import surg_envs
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize, DummyVecEnv
from stable_baselines3.common.callbacks import BaseCallback
torch.set_num_threads(1)
p = argparse.ArgumentParser()
p.add_argument("--env", default="SurgEnvs/BeatingHeart-v2")
p.add_argument("--kw", default='{"action_mode":"origin_twist","obs_mode":"relative","max_linear_velocity":0.1,"max_angular_velocity":1.0}')
p.add_argument("--train-kw", default='{}')
p.add_argument("--hp", default='{}')
p.add_argument("--pk", default='dict(log_std_init=-1.0, net_arch=dict(pi=[64,64], vf=[128,128]))')
p.add_argument("--n-envs", type=int, default=16)
p.add_argument("--steps", type=int, default=300000)
p.add_argument("--eval-every", type=int, default=50000)
p.add_argument("--norm", type=int, default=1)
p.add_argument("--out", default="/tmp/hl/probe.json")
p.add_argument("--seed", type=int, default=0)
p.add_argument("--shape", default="")  # "sp,sr": potential -(e_mm/sp + e_deg/sr), gamma = hp gamma
p.add_argument("--shape-only", type=int, default=0)
p.add_argument("--cap", type=float, default=0)  # termination charge: at most cap steps
a = p.parse_args()
kw = json.loads(a.kw); tkw = {**kw, **json.loads(a.train_kw)}
hp = dict(n_steps=128, batch_size=512, n_epochs=10, gamma=0.9, gae_lambda=0.9, learning_rate=3e-4, clip_range=0.2, ent_coef=0.0)
hp.update(json.loads(a.hp))

class Shape(gym.Wrapper):
    def __init__(s, env, sp, sr, g):
        super().__init__(env); s.sp, s.sr, s.g = sp, sr, g
    def phi(s, info): return -(info["position_error_mm"] / s.sp + info["orientation_error_deg"] / s.sr)
    def reset(s, **k):
        o, info = s.env.reset(**k); s.last = s.phi(info); return o, info
    def step(s, act):
        o, r, te, tr, info = s.env.step(act)
        if a.cap:
            term = info["reward_terms"]["termination"]; c = np.log1p(0.5e6 * 0.05**2)
            r = r + term - min(term / c, a.cap) * c
        ph = 0.0 if te else s.phi(info)
        f = s.g * ph - s.last; s.last = ph
        return o, (0.0 if a.shape_only else r) + f, te, tr, info
wrap = None
if a.shape or a.cap:
    sp, sr = map(float, a.shape.split(",")) if a.shape else (1e30, 1e30)
    wrap = lambda e: Shape(e, sp, sr, hp["gamma"])
venv = make_vec_env(a.env, n_envs=a.n_envs, seed=a.seed, env_kwargs=tkw, vec_env_cls=DummyVecEnv, wrapper_class=wrap)
if a.norm: venv = VecNormalize(venv, norm_obs=True, norm_reward=bool(hp.pop("norm_reward", 1)), gamma=hp["gamma"])
else: hp.pop("norm_reward", None)
model = PPO("MlpPolicy", venv, seed=a.seed, policy_kwargs=eval(a.pk), verbose=0, device="cpu", **hp)

def evaluate(seeds=(10000,)):
    res = []
    for s in seeds:
        env = gym.make(a.env, **kw); obs, _ = env.reset(seed=s); pe, oe = [], []
        while True:
            o = venv.normalize_obs(obs) if a.norm else obs
            act, _ = model.predict(o, deterministic=True)
            obs, r, te, tr, info = env.step(act)
            pe.append(info["position_error_mm"]); oe.append(info["orientation_error_deg"])
            if te or tr: break
        res.append((float(np.sqrt(np.mean(np.square(pe)))), float(np.sqrt(np.mean(np.square(oe)))), len(pe)))
    return res
log = []
class CB(BaseCallback):
    def __init__(s): super().__init__(); s.next = a.eval_every; s.t0 = time.time()
    def _on_step(s):
        if s.num_timesteps >= s.next:
            s.next += a.eval_every
            ev = evaluate(); std = float(np.exp(model.policy.log_std.detach()).mean())
            lg = model.logger.name_to_value
            row = dict(steps=s.num_timesteps, wall=time.time() - s.t0, eval=ev, std=std,
                       kl=lg.get("train/approx_kl"), clip=lg.get("train/clip_fraction"), ev_var=lg.get("train/explained_variance"))
            ep = [e["r"] / e["l"] for e in model.ep_info_buffer] if model.ep_info_buffer else []
            row["rps"] = float(np.mean(ep)) if ep else None
            row["len"] = float(np.mean([e["l"] for e in model.ep_info_buffer])) if ep else None
            row = json.loads(json.dumps(row, default=float)); log.append(row); print(json.dumps(row), flush=True)
            json.dump(dict(args=vars(a), log=log), open(a.out, "w"))
        return True
print("eval untrained", evaluate(), flush=True)
model.learn(a.steps, callback=CB())
model.save(a.out.replace(".json", ".zip"))
if a.norm: venv.save(a.out.replace(".json", "_vn.pkl"))
print("final 3 seeds", evaluate((10000, 10001, 10002)), flush=True)
