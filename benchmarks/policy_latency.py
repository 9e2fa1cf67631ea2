"""RNNPB against ACT on CPU, same dataset, same run: ``select_action`` latency at batch 1 and training
samples per second. Target: RNNPB at most 1 ms a step (median, one thread) and at least 40x faster
than ACT; the pre- and postprocessor's cost per step is printed beside it.

Latency: closed-loop steps in ``lerobot_fls/PegTransfer-v0`` (endoscope image + state), timing
``select_action`` alone (the env, the image conversion and the processors are outside its timer; the
processors are timed apart).
ACT runs with ``n_action_steps=1``, so that it also runs its network at every step, as RNNPB does;
with its default chunking (one forward per ``chunk_size`` steps) its mean per-step cost is divided by
about the chunk size, but a step that plans still costs the full forward. Training: forward, backward
and Adam step on batches drawn once from the dataset (loading is outside the timer); an RNNPB sample
is an episode prefix of up to ``sequence_length`` + 1 frames, timed in each training stage
(autoencoder; RNN on the frozen autoencoder's cached latents), an ACT sample one frame with its
``chunk_size`` actions.

    MUJOCO_GL=egl python benchmarks/policy_latency.py [--dataset-root DIR] [--steps 200]

Without ``--dataset-root`` it records 3 scripted-oracle episodes into a temporary folder first.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.policies.factory import make_policy, make_policy_config, make_pre_post_processors
from lerobot.utils.import_utils import register_third_party_plugins

from lerobot_fls.env import PegTransferEnv
from lerobot_fls.latency import select_action_latency_ms
from lerobot_fls.recording import VIDEO_BACKEND, record_oracle_dataset

TARGET_RNNPB_MS = 1.0
TARGET_SPEEDUP = 40.0
POLICY_OVERRIDES = {
    "rnnpb": {},
    "act": {"n_action_steps": 1, "pretrained_backbone_weights": None},  # no download, a forward per step
}
RNNPB_STAGES = {"autoencoder": {"autoencoder_steps": 10**9}, "rnn": {"autoencoder_steps": 0}}


def training_samples_per_s(policy, batches: list[dict], updates: int) -> float:
    """Samples per second of forward + backward + Adam step (+ the policy's ``update()``, as
    lerobot-train calls it), cycling over ``batches``."""
    policy.train()
    optimizer = torch.optim.Adam(policy.get_optim_params(), lr=1e-4)
    samples, elapsed = 0, 0.0
    for i in range(updates + 1):
        batch = batches[i % len(batches)]
        start = time.perf_counter()
        loss, _ = policy.forward(batch)
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
        if callable(getattr(policy, "update", None)):
            policy.update()
        if i > 0:  # the first update allocates
            elapsed += time.perf_counter() - start
            samples += len(batch["action"])
    return samples / elapsed


def measure(
    policy_type: str, root: Path, repo_id: str, env: PegTransferEnv, steps: int, updates: int, batch_size: int
) -> dict:
    meta = LeRobotDatasetMetadata(repo_id, root=root)
    cfg = make_policy_config(policy_type, device="cpu", push_to_hub=False, **POLICY_OVERRIDES[policy_type])
    preprocessor, postprocessor = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    dataset = LeRobotDataset(
        repo_id, root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta), video_backend=VIDEO_BACKEND
    )
    loader = torch.utils.data.DataLoader(
        dataset, batch_size=batch_size, shuffle=True, generator=torch.Generator().manual_seed(0)
    )
    batches = [preprocessor(batch) for batch, _ in zip(loader, range(4), strict=False)]
    stages = RNNPB_STAGES if policy_type == "rnnpb" else {"": {}}
    samples_per_s = {}
    for stage, overrides in stages.items():
        for name, value in overrides.items():
            setattr(cfg, name, value)
        samples_per_s[stage] = training_samples_per_s(make_policy(cfg, ds_meta=meta), batches, updates)
    policy = make_policy(cfg, ds_meta=meta).eval()
    latency = select_action_latency_ms(policy, preprocessor, postprocessor, env, steps)
    params = sum(p.numel() for p in policy.parameters() if p.requires_grad)  # trained, not averages
    return {"params": params, "latency_ms": latency, "samples_per_s": samples_per_s}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--dataset-root", type=Path, help="a LeRobotDataset of the FLS env (default: record one)"
    )
    parser.add_argument("--repo-id", default="local/fls_benchmark")
    parser.add_argument("--steps", type=int, default=200, help="timed select_action calls per policy")
    parser.add_argument("--updates", type=int, default=20, help="timed training updates per policy")
    parser.add_argument("--batch-size", type=int, default=8)
    args = parser.parse_args()
    register_third_party_plugins()  # --policy.type=rnnpb, as lerobot-train finds it
    torch.manual_seed(0)
    with tempfile.TemporaryDirectory() as tmp:
        root = args.dataset_root
        if root is None:
            root = Path(tmp) / "oracle"
            record_oracle_dataset(root, args.repo_id, episodes=3)
        env = PegTransferEnv()
        results = {
            name: measure(name, root, args.repo_id, env, args.steps, args.updates, args.batch_size)
            for name in POLICY_OVERRIDES
        }
        env.close()

    print(
        f"{'policy':8s} {'params':>10s} {'select_action median':>21s} {'p90':>8s} {'processors':>11s}"
        "   train samples/s"
    )
    for name, r in results.items():
        rates = ", ".join(
            f"{stage + ' ' if stage else ''}{rate:.1f}" for stage, rate in r["samples_per_s"].items()
        )
        select_action, processors = r["latency_ms"]["select_action"], r["latency_ms"]["processors"]
        print(
            f"{name:8s} {r['params']:10d} {np.median(select_action):18.2f} ms "
            f"{np.percentile(select_action, 90):5.2f} ms {np.median(processors):8.2f} ms   {rates}"
        )
    rnnpb_ms = float(np.median(results["rnnpb"]["latency_ms"]["select_action"]))
    speedup = float(np.median(results["act"]["latency_ms"]["select_action"])) / rnnpb_ms
    print(
        f"RNNPB select_action: {rnnpb_ms:.2f} ms on {torch.get_num_threads()} thread(s) "
        f"(target <= {TARGET_RNNPB_MS:.0f} ms: "
        f"{'met' if rnnpb_ms <= TARGET_RNNPB_MS else 'NOT met'}); "
        f"{speedup:.1f}x faster than ACT (target >= {TARGET_SPEEDUP:.0f}x: "
        f"{'met' if speedup >= TARGET_SPEEDUP else 'NOT met'})"
    )


if __name__ == "__main__":
    main()
