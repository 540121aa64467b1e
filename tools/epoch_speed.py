"""Time 60 training batches of a network on random windows, with or without the allocator tuning
(fdid/learn/allocator.py), and print wall, user and system seconds and the minor page faults.

    .venv/bin/python tools/epoch_speed.py dclnn           # glibc's defaults
    .venv/bin/python tools/epoch_speed.py dclnn --keep    # fdid train's allocator settings
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np
import torch
from torch import nn

from fdid.learn.allocator import keep_freed_memory
from fdid.learn.models import AutoEnc, AutoEncConfig, Dclnn, DclnnConfig
from fdid.learn.train import seed_everything

BATCH, BATCHES = 256, 60


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("net", choices=["dclnn", "autoenc"])
    p.add_argument("--keep", action="store_true", help="keep freed memory, as fdid train does")
    args = p.parse_args()
    if args.keep:
        keep_freed_memory()
    seed_everything(0, 2)
    n = BATCH * BATCHES
    x = torch.from_numpy(np.random.default_rng(0).normal(size=(n, 25, 6)).astype(np.float32))
    y = torch.from_numpy(np.random.default_rng(1).integers(0, 20, n))
    net = Dclnn(DclnnConfig(lstm_units=64)) if args.net == "dclnn" else AutoEnc(AutoEncConfig())
    loss_fn = nn.CrossEntropyLoss() if args.net == "dclnn" else nn.MSELoss()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    net.train()
    r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
    for i in range(0, n, BATCH):
        xb = x[i : i + BATCH]
        loss = loss_fn(net(xb), y[i : i + BATCH] if args.net == "dclnn" else xb)
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(net.parameters(), 5.0)
        opt.step()
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    print(
        f"{args.net} {'kept' if args.keep else 'default'}: wall {time.monotonic() - t0:.2f} s, "
        f"user {r1.ru_utime - r0.ru_utime:.2f} s, system {r1.ru_stime - r0.ru_stime:.2f} s, "
        f"{r1.ru_minflt - r0.ru_minflt} minor faults, last loss {loss.item():.6f}"
    )


if __name__ == "__main__":
    main()
