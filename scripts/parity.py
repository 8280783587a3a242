#!/usr/bin/env python3
"""Reproduces navrl's policy decision in numpy from an exported policy file.

usage: parity.py POLICY.safetensors CASES.json [--tol 1e-5]

CASES.json holds {"states": [[...], ...], "prev": [[dv, dw], ...], "actions": [[...], ...]}:
raw stacked states z = [s_t, s_{t-1}] (eq. 3), previous actions, and the actions the
Rust policy chose. Exits 1 if any action differs by more than the tolerance.
Needs numpy and the `safetensors` package (PyPI).
"""
import argparse, json, sys
import numpy as np
from safetensors import safe_open

p = argparse.ArgumentParser()
p.add_argument("policy")
p.add_argument("cases")
p.add_argument("--tol", type=float, default=1e-5)
a = p.parse_args()

with safe_open(a.policy, framework="np") as f:
    meta = f.metadata()
    t = {k: f.get_tensor(k).astype(np.float32) for k in f.keys()}
arch = json.loads(meta["navrl.arch"])
norm = json.loads(meta["navrl.normalizer"])
variant = arch["variant"]
if variant == "ppo":
    sys.exit("ppo policies: the deterministic action is the Gaussian mean; not covered here")

# eq. 2: (s - mu) / (sigma + eps), per feature of s_t, on both halves, clipped.
count = norm["count"]
mean = np.array(norm["mean"], dtype=np.float64)
m2 = np.array(norm["m2"], dtype=np.float64)
std = np.sqrt(m2 / count) if count >= 2 else np.ones_like(mean)
mu32 = mean.astype(np.float32)
inv32 = (np.float32(1.0) / (std.astype(np.float32) + np.float32(norm["eps"]))).astype(np.float32)
clip = np.float32(norm["clip"])

def normalise(z):
    d = mu32.shape[0]
    blocks = z.reshape(-1, d)
    return np.clip((blocks - mu32) * inv32, -clip, clip).reshape(-1)

def lin(name, x, bias=True):
    y = t[name + ".w"] @ x
    return y + t[name + ".b"] if bias else y

sigmoid = lambda x: 1.0 / (1.0 + np.exp(-x))
relu = lambda x: np.maximum(x, 0.0)

def encode(e, aprev):
    if variant == "no-dr":
        return e
    h = relu(lin("enc.proj", e))  # eq. 9
    g = sigmoid(lin("enc.gate", np.concatenate([e, aprev]))) if variant != "no-gate" else 1.0  # eq. 10
    u = g * h + arch["alpha"] * lin("enc.res", e, bias=False)
    m, v = u.mean(), ((u - u.mean()) ** 2).mean()
    return t["enc.norm.gamma"] * (u - m) / np.sqrt(v + 1e-5) + t["enc.norm.beta"]  # eq. 11

def act(z):
    x = relu(lin("actor.mu.l0", z))
    x = relu(lin("actor.mu.l1", x))
    mu = np.tanh(lin("actor.mu.l2", x))
    beta = arch["beta"] if variant != "no-smooth" else 0.0
    if beta > 0:
        mu = mu + beta * np.tanh(lin("actor.corr", z, bias=False))  # eq. 12
    return mu / (1.0 + beta)

cases = json.load(open(a.cases))
worst = 0.0
for z, prev, want in zip(cases["states"], cases["prev"], cases["actions"]):
    z = np.array(z, dtype=np.float32)
    got = act(encode(normalise(z), np.array(prev, dtype=np.float32)).astype(np.float32))
    worst = max(worst, float(np.max(np.abs(got - np.array(want, dtype=np.float64)))))
n = len(cases["states"])
print(f"{n} decisions, variant {variant}, max |numpy - rust| = {worst:.3g} (tolerance {a.tol:g})")
sys.exit(0 if worst <= a.tol and n > 0 else 1)
