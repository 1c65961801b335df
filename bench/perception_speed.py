"""Training and inference speed of perception networks, float32 against bfloat16 (BENCHMARKS).

Usage (from the repository root, after `make demo` or `make test` made .venv; an idle machine):

    .venv/bin/python bench/perception_speed.py
    .venv/bin/python bench/perception_speed.py --stages 32,64,128,192 --decoder-width 64

Per network (the shipped architecture, 16, 32, 64, 96 channels with a 32-channel decoder, unless
``--stages`` and ``--decoder-width`` say otherwise) and per precision: frames per second of
``eqa train perception``'s training step (forward, the three losses, backward, Adam; batch 32 of
160 px frames, random data, all threads), and milliseconds per frame of inference on one core in
a batch of 25 (as the modular rows run it). bfloat16 is CPU autocast with channels-last memory,
as ``--bf16`` trains; it is fast only where the CPU has AVX-512 BF16 (the flags are printed).
"""

from __future__ import annotations

import argparse
import time

import torch
import torch.nn.functional as F

from eqa.house.catalog import SEMANTIC_NAMES
from eqa.models.perception import STAGES, PerceptionNet


def _train_fps(net: PerceptionNet, steps: int, threads: int) -> float:
    torch.set_num_threads(threads)
    gen = torch.Generator().manual_seed(0)
    x = torch.rand(32, 3, 160, 160, generator=gen).contiguous(memory_format=torch.channels_last)
    seg = torch.randint(0, len(SEMANTIC_NAMES), (32, 80, 80), generator=gen)
    depth = torch.rand(32, 80, 80, generator=gen) * 5
    opt = torch.optim.Adam(net.parameters())

    def step() -> None:
        opt.zero_grad()
        out = net(x)
        loss = F.cross_entropy(out["seg"], seg) + 10 * F.smooth_l1_loss(out["depth"], depth)
        loss = loss + 10 * F.smooth_l1_loss(out["rgb"], F.avg_pool2d(x, 2))
        loss.backward()
        opt.step()

    net.train()
    for _ in range(2):  # warm-up: oneDNN picks its kernels
        step()
    t = time.perf_counter()
    for _ in range(steps):
        step()
    return 32 * steps / (time.perf_counter() - t)


@torch.inference_mode()
def _infer_ms(net: PerceptionNet, reps: int) -> float:
    torch.set_num_threads(1)
    net.eval()
    x = torch.rand(25, 3, 160, 160).contiguous(memory_format=torch.channels_last)
    net(x)
    t = time.perf_counter()
    for _ in range(reps):
        net(x)
    return (time.perf_counter() - t) / (25 * reps) * 1000


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stages", default=",".join(map(str, STAGES)))
    ap.add_argument("--decoder-width", type=int, default=32)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    args = ap.parse_args()
    stages = tuple(int(v) for v in args.stages.split(","))
    flags = open("/proc/cpuinfo").read().split()
    print(f"avx512_bf16: {'avx512_bf16' in flags}, amx_bf16: {'amx_bf16' in flags}")
    for bf16 in (False, True):
        torch.manual_seed(0)
        net = PerceptionNet(len(SEMANTIC_NAMES), args.decoder_width, stages=stages, bf16=bf16)
        if bf16:
            net = net.to(memory_format=torch.channels_last)
        params = sum(p.numel() for p in net.parameters())
        fps = _train_fps(net, args.steps, args.threads)
        ms = _infer_ms(net, 4)
        name = "bfloat16" if bf16 else "float32"
        print(
            f"stages {args.stages} decoder {args.decoder_width} ({params:,} weights), {name}:"
            f" training {fps:.1f} frames/s on {args.threads} threads,"
            f" inference {ms:.2f} ms a frame on one core"
        )


if __name__ == "__main__":
    main()
