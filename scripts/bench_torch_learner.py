#!/usr/bin/env python3
"""PyTorch reference for `alam bench learner`: the same network, loss and update on the CPU.

One update = 1 epoch of 4 mini-batches over synthetic data, as in `alam_ppo::bench`:
gather the mini-batch, actor and critic forward ([512, 256, 128], ELU, same input), masked
Gaussian log-prob, clipped surrogate, clipped value loss, entropy, KL of the mini-batch for
the adaptive learning rate, backward, global gradient-norm clip 1.0 and an Adam step.
Prints one JSON object with the same fields as `alam bench learner --json`.

    python3 scripts/bench_torch_learner.py --obs 48 --threads 2
"""

import argparse
import json
import math
import statistics
import time

import torch
from torch import nn


def mlp(inp, hidden, out):
    layers, last = [], inp
    for h in hidden:
        layers += [nn.Linear(last, h), nn.ELU()]
        last = h
    layers.append(nn.Linear(last, out))
    return nn.Sequential(*layers)


class ActorCritic(nn.Module):
    def __init__(self, obs, actions, hidden):
        super().__init__()
        self.actor = mlp(obs, hidden, actions)
        self.critic = mlp(obs, hidden, 1)
        self.log_std = nn.Parameter(torch.zeros(actions))


LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)


def update(model, opt, data, mini_batch, clip=0.2, value_coef=1.0, entropy_coef=0.01):
    n = data["obs"].shape[0]
    order = torch.randperm(n)
    split = [0.0, 0.0, 0.0]
    for k in range(n // mini_batch):
        idx = order[k * mini_batch:(k + 1) * mini_batch]
        t0 = time.perf_counter()
        obs, act, mask = data["obs"][idx], data["actions"][idx], data["masks"][idx]
        old_lp, adv = data["log_probs"][idx], data["advantages"][idx]
        ret, old_v, old_mu = data["returns"][idx], data["values"][idx], data["means"][idx]
        old_std = model.log_std.detach().exp()
        mu, v = model.actor(obs) * mask, model.critic(obs)
        log_std = model.log_std
        z = (act - mu) / log_std.exp()
        log_prob = ((-0.5 * z * z - log_std - LOG_SQRT_2PI) * mask).sum(1, keepdim=True)
        entropy = ((log_std + 0.5 + LOG_SQRT_2PI) * mask).sum(1).mean()
        ratio = (log_prob - old_lp).exp()
        surrogate = -adv * ratio
        clipped = -adv * ratio.clamp(1 - clip, 1 + clip)
        policy_loss = torch.max(surrogate, clipped).mean()
        v_clipped = old_v + (v - old_v).clamp(-clip, clip)
        value_loss = torch.max((v - ret) ** 2, (v_clipped - ret) ** 2).mean()
        loss = policy_loss + value_coef * value_loss - entropy_coef * entropy
        with torch.no_grad():
            s0, s1 = old_std, log_std.exp()
            kl = ((torch.log(s1 / s0) + (s0**2 + (old_mu - mu) ** 2) / (2 * s1**2) - 0.5) * mask).sum(1).mean()
            kl.item()
        t1 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        t2 = time.perf_counter()
        opt.step()
        t3 = time.perf_counter()
        split[0] += t1 - t0
        split[1] += t2 - t1
        split[2] += t3 - t2
    return split


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--obs", type=int, required=True)
    p.add_argument("--actions", type=int, default=12)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--mini-batch", default="24576,4096")
    p.add_argument("--inference-batch", type=int, default=4096)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    hidden = [512, 256, 128]
    updates = []
    for mb in [int(x) for x in a.mini_batch.split(",")]:
        n = 4 * mb
        data = {
            "obs": torch.randn(n, a.obs),
            "actions": torch.randn(n, a.actions),
            "masks": torch.ones(n, a.actions),
            "log_probs": torch.full((n, 1), -12.0),
            "advantages": torch.randn(n, 1),
            "returns": torch.randn(n, 1),
            "values": torch.randn(n, 1),
            "means": torch.randn(n, a.actions),
        }
        model = ActorCritic(a.obs, a.actions, hidden)
        opt = torch.optim.Adam(model.parameters(), lr=1e-3)
        update(model, opt, data, mb)  # warm-up
        rates, split = [], [0.0, 0.0, 0.0]
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            s = update(model, opt, data, mb)
            rates.append(n / (time.perf_counter() - t0))
            split = [x + y for x, y in zip(split, s)]
        total = sum(split)
        updates.append({
            "mini_batch": mb,
            "samples_per_second": statistics.median(rates),
            "forward_share": split[0] / total,
            "backward_share": split[1] / total,
            "optimizer_share": split[2] / total,
        })
    model = ActorCritic(a.obs, a.actions, hidden)
    x = torch.randn(a.inference_batch, a.obs)
    times = []
    with torch.inference_mode():
        for _ in range(a.repeats + 1):
            t0 = time.perf_counter()
            model.actor(x)[0, 0].item()
            times.append((time.perf_counter() - t0) * 1e3)
    print(json.dumps({
        "network": f"obs {a.obs}, actions {a.actions}, actor {hidden}, critic {hidden}, ELU (PyTorch {torch.__version__}, {a.threads} threads)",
        "updates": updates,
        "inference_ms": statistics.median(times[1:]),
        "inference_batch": a.inference_batch,
    }))


if __name__ == "__main__":
    main()
