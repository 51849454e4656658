"""Time an EfficientNet-B0 (features only) training step on CPU.

step = forward + .sum() + backward, grads zeroed every step, no optimizer.
Usage: python b0_step.py [N]   (N timed steps, default 20; 3 warm-up steps first)
"""
import statistics
import sys
import time

import torch
import torchvision

WARMUP = 3
BATCH, C, H, W = 16, 3, 96, 96


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    torch.set_num_threads(2)
    torch.manual_seed(0)

    model = torchvision.models.efficientnet_b0(weights=None).features
    model.train()
    x = torch.randn(BATCH, C, H, W)

    print(f"torch={torch.__version__} torchvision={torchvision.__version__} "
          f"threads={torch.get_num_threads()} batch={BATCH}x{C}x{H}x{W}", flush=True)

    def step():
        model.zero_grad(set_to_none=True)
        t0 = time.perf_counter()
        out = model(x)
        out.sum().backward()
        return (time.perf_counter() - t0) * 1000.0

    for i in range(WARMUP):
        print(f"warmup {i} {step():.1f} ms", flush=True)

    times = []
    for i in range(n):
        ms = step()
        times.append(ms)
        print(f"step {i} {ms:.1f} ms", flush=True)

    print(f"median_ms={statistics.median(times):.1f} min_ms={min(times):.1f} "
          f"max_ms={max(times):.1f} steps={n}", flush=True)


if __name__ == "__main__":
    main()
