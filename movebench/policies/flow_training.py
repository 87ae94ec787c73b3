"""Training of the flow-matching chunk policy on MoveBench demonstrations (issue 10).

    movebench train --arch flow --demos demos/ --out runs/flow      (movebench.cli.train)

Data as for behaviour cloning (:mod:`movebench.policies.training`: the same demo reader,
training pairs with hold-row padding, split by episode, normalisation statistics of
the training split). Each step draws, per pair, the noise ``eps ~ N(0, I)`` and the
flow time ``t ~ U(0, 1)`` from a seeded generator and minimises the rectified-flow loss
(:func:`movebench.policies.flow.flow_matching_loss`, the RTC reference's
``FlowPolicy.loss``). AdamW with cosine decay, seeded split / initialisation / batch
order / noise, ``torch.set_num_threads(threads)`` (default 1).

Per epoch (``training_curve.csv``): the mean training loss, the validation loss at a
fixed draw of noise and times (comparable across epochs), and the translation RMSE
(mm/step) and gripper MAE of chunks *sampled* with the policy's Euler sampler from a
fixed noise draw on up to ``val_samples`` validation pairs: what the policy executes.

Resuming (``state_path``; ``movebench train --arch flow`` keeps ``train_state.pt`` in its
``--out``): after every epoch the model, AdamW, the schedule, both generators, the
history and the weak snapshot are written atomically; a run started with an existing
state file continues after its last epoch and ends with the same weights and history
as an uninterrupted run (tested). The file records what it was trained on (configs,
pair counts, every demo's env and seed); a state written for anything else is refused.
"""
from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from movebench.policies.encoding import MOTION_DIM, NormStats, param_count
from movebench.policies.flow import FlowChunkPolicy, FlowConfig, VelocityField, flow_matching_loss
from movebench.policies.training import DemoEpisode, build_dataset, normalised_pairs, split_episodes

#: The resumable training state in a ``movebench train --arch flow`` output folder.
TRAIN_STATE_FILE = "train_state.pt"
#: Version of the state file's layout.
TRAIN_STATE_FORMAT = "movebench-flow-train-state-v1"

#: The curves ``write_curve`` draws for a flow run: (history key, legend).
FLOW_CURVES = (("loss", "train flow-matching loss"), ("val_loss", "val flow-matching loss (fixed noise, t)"))
FLOW_LOSS_LABEL = "velocity MSE (model space)"


@dataclass(frozen=True)
class FlowTrainConfig:
    """Optimisation settings of the flow policy (saved in the summary and the checkpoint metadata).

    Attributes
    ----------
    epochs, batch_size, lr :
        Passes over the training pairs, pairs per step, AdamW's initial learning rate
        (cosine-decayed to ``lr * final_lr_fraction``).
    weight_decay :
        AdamW decoupled weight decay.
    val_fraction :
        Share of *episodes* held out for validation.
    val_samples :
        Validation pairs whose sampled chunks are scored each epoch (the first ones of a
        seeded permutation).
    seed, threads :
        Seed of the split, the initialisation, the batch order and the noise; torch CPU threads.
    """

    epochs: int = 100
    batch_size: int = 256
    lr: float = 1e-3
    final_lr_fraction: float = 0.05
    weight_decay: float = 1e-4
    val_fraction: float = 0.1
    val_samples: int = 1024
    seed: int = 0
    threads: int = 1

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "threads", "val_samples"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"FlowTrainConfig.{name}: expected an int >= 1, got {v!r}")
        for name in ("lr", "final_lr_fraction", "weight_decay"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ValueError(f"FlowTrainConfig.{name}: expected a finite number >= 0, got {v!r}")
        if self.lr <= 0:
            raise ValueError(f"FlowTrainConfig.lr: expected > 0, got {self.lr}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"FlowTrainConfig.val_fraction: expected a fraction in [0, 1), got {self.val_fraction}")


@dataclass
class FlowTrainResult:
    """What :func:`train_flow_policy` returns.

    Attributes
    ----------
    policy : FlowChunkPolicy
        The model after the last epoch, with the training record in ``metadata``.
    history : list of dict
        One row per epoch: ``epoch``, ``loss``, ``val_loss``, ``val_xyz_rmse_mm``,
        ``val_gripper_mae``, ``wall_s`` (cumulative; NaN validation without a split).
    snapshots : dict of int to FlowChunkPolicy
        Copies after the epochs in ``snapshot_epochs`` (BID's weak policy).
    """

    policy: FlowChunkPolicy
    history: list[dict[str, float]]
    snapshots: dict[int, FlowChunkPolicy]


@torch.no_grad()
def _validate(model: VelocityField, f: torch.Tensor, c: torch.Tensor, noise: torch.Tensor, t: torch.Tensor,
              n_sample: int, stats: NormStats) -> dict[str, float]:
    """Validation loss at fixed (noise, t) and the error of chunks sampled from ``noise[:n_sample]``."""
    model.eval()
    ctx = model.context(f)
    out = {"loss": float(flow_matching_loss(model, ctx, c, noise, t))}
    x = FlowChunkPolicy(model, stats).integrate(noise[:n_sample], ctx[:n_sample])  # the policy's sampler
    err_m = (x[..., :3] - c[:n_sample, :, :3]) * torch.as_tensor(stats.action_std[:3], dtype=torch.float32)
    out["xyz_rmse_mm"] = float(err_m.pow(2).mean().sqrt()) * 1e3
    out["gripper_mae"] = float((x[..., MOTION_DIM].clamp(-1, 1) - c[:n_sample, :, MOTION_DIM]).abs().mean())
    model.train()
    return out


class TrainStateError(ValueError):
    """A training state file that cannot be resumed here (another run's, or unreadable)."""


def _save_state(path: Path, state: dict[str, Any]) -> None:
    """Write ``state`` to ``path`` atomically (a killed run leaves the previous epoch's state)."""
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def _load_state(path: Path, fingerprint: dict[str, Any]) -> dict[str, Any]:
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 (any unreadable file gets the same message)
        raise TrainStateError(f"{path}: not a readable training state ({exc}); delete it to start afresh") from None
    if not isinstance(state, dict) or state.get("format") != TRAIN_STATE_FORMAT:
        raise TrainStateError(f"{path}: expected format {TRAIN_STATE_FORMAT!r}; delete it to start afresh")
    if state["fingerprint"] != fingerprint:
        diff = sorted(k for k in fingerprint if state["fingerprint"].get(k) != fingerprint[k])
        raise TrainStateError(f"{path}: written by another training run (differs in {', '.join(diff)}); "
                              f"use another --out or delete it to start afresh")
    return state


def train_flow_policy(episodes: Sequence[DemoEpisode], config: FlowConfig = FlowConfig(),  # noqa: B008 (frozen)
                      train_config: FlowTrainConfig = FlowTrainConfig(), *,  # noqa: B008 (frozen)
                      snapshot_epochs: Iterable[int] = (),
                      state_path: str | os.PathLike | None = None,
                      log: Callable[[str], None] | None = print) -> FlowTrainResult:
    """Fit a :class:`~movebench.policies.flow.FlowChunkPolicy` to ``episodes`` (module docstring).

    ``state_path``: where the resumable state is written after every epoch and, if it
    exists, read from first (None: not resumable).

    Raises
    ------
    TrainStateError
        ``state_path`` holds another run's state or is unreadable.
    """
    tc = train_config
    torch.set_num_threads(tc.threads)
    torch.manual_seed(tc.seed)
    rng = np.random.default_rng(tc.seed)
    gen = torch.Generator().manual_seed(tc.seed)
    ds = build_dataset(episodes, config)
    train_eps, val_eps = split_episodes(len(episodes), tc.val_fraction, tc.seed)
    train_rows = np.flatnonzero(np.isin(ds.episode, train_eps))
    val_rows = np.flatnonzero(np.isin(ds.episode, val_eps))
    stats = NormStats.fit(ds.feats[train_rows], ds.chunks[train_rows])
    f_train, c_train = normalised_pairs(ds, train_rows, stats)
    val_order = rng.permutation(len(val_rows))  # the scored subset first
    f_val, c_val = normalised_pairs(ds, val_rows[val_order], stats)
    val_gen = torch.Generator().manual_seed(tc.seed + 1)
    noise_val = torch.randn(c_val.shape, generator=val_gen)
    t_val = torch.rand(len(val_rows), generator=val_gen)
    n_sample = min(tc.val_samples, len(val_rows))

    model = VelocityField(config, config.feature_dim)
    opt = torch.optim.AdamW(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    steps_per_epoch = max(1, int(np.ceil(len(train_rows) / tc.batch_size)))
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=tc.epochs * steps_per_epoch,
                                                       eta_min=tc.lr * tc.final_lr_fraction)
    if log:
        log(f"{len(episodes)} episodes ({len(train_eps)} train / {len(val_eps)} val), "
            f"{len(train_rows)} / {len(val_rows)} pairs, {param_count(model)} parameters")
    history: list[dict[str, float]] = []
    snapshot_at = {int(e) for e in snapshot_epochs}
    snapshot_weights: dict[int, dict[str, torch.Tensor]] = {}
    fingerprint = {"config": asdict(config), "train_config": asdict(tc), "snapshot_epochs": sorted(snapshot_at),
                   "episodes": len(episodes), "train_pairs": int(len(train_rows)), "val_pairs": int(len(val_rows)),
                   "demos": sorted((ep.env_id, int(ep.seed)) for ep in episodes)}
    state_file = None if state_path is None else Path(state_path)
    if state_file is not None and state_file.exists():
        state = _load_state(state_file, fingerprint)
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        rng.bit_generator.state = state["numpy_rng"]
        gen.set_state(state["torch_generator"])
        history, snapshot_weights = state["history"], state["snapshots"]
        if log:
            log(f"resuming {state_file} after epoch {len(history)} of {tc.epochs}")
    t0 = time.perf_counter() - (history[-1]["wall_s"] if history else 0.0)
    model.train()
    for epoch in range(len(history) + 1, tc.epochs + 1):
        order = torch.as_tensor(rng.permutation(len(train_rows)))
        total = 0.0
        for b in range(steps_per_epoch):
            idx = order[b * tc.batch_size:(b + 1) * tc.batch_size]
            chunks = c_train[idx]
            noise = torch.randn(chunks.shape, generator=gen)
            t = torch.rand(len(idx), generator=gen)
            loss = flow_matching_loss(model, model.context(f_train[idx]), chunks, noise, t)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(idx)
        row: dict[str, float] = {"epoch": epoch, "loss": total / len(train_rows)}
        val = _validate(model, f_val, c_val, noise_val, t_val, n_sample, stats) if len(val_rows) else {}
        for k in ("loss", "xyz_rmse_mm", "gripper_mae"):
            row[f"val_{k}"] = val.get(k, float("nan"))
        row["wall_s"] = time.perf_counter() - t0
        history.append(row)
        if epoch in snapshot_at:
            snapshot_weights[epoch] = {k: v.detach().clone() for k, v in model.state_dict().items()}
        if state_file is not None:
            _save_state(state_file, {"format": TRAIN_STATE_FORMAT, "fingerprint": fingerprint,
                                     "model": model.state_dict(), "optimizer": opt.state_dict(),
                                     "scheduler": sched.state_dict(), "numpy_rng": rng.bit_generator.state,
                                     "torch_generator": gen.get_state(), "history": history,
                                     "snapshots": snapshot_weights})
        if log and (epoch == 1 or epoch % max(1, tc.epochs // 10) == 0 or epoch == tc.epochs):
            log(f"epoch {epoch:4d}  loss {row['loss']:.4f}  val_loss {row['val_loss']:.4f}  "
                f"val_xyz_rmse {row['val_xyz_rmse_mm']:.2f} mm/step  val_gripper_mae {row['val_gripper_mae']:.3f}  "
                f"{row['wall_s']:.1f} s")
    snapshots: dict[int, FlowChunkPolicy] = {}
    for epoch, weights in sorted(snapshot_weights.items()):
        early = VelocityField(config, config.feature_dim)
        early.load_state_dict(weights)
        snapshots[epoch] = FlowChunkPolicy(early, stats, {"epoch": epoch, "snapshot_of": "training run"})
    metadata = {
        "arch": "flow", "train_config": asdict(tc),
        "episodes": len(episodes), "train_episodes": int(len(train_eps)), "val_episodes": int(len(val_eps)),
        "train_pairs": int(len(train_rows)), "val_pairs": int(len(val_rows)),
        "envs": sorted({ep.env_id for ep in episodes}),
        "demo_seeds": [min(ep.seed for ep in episodes), max(ep.seed for ep in episodes)],
        "parameters": param_count(model), "train_wall_s": history[-1]["wall_s"],
        "final": history[-1],
    }
    return FlowTrainResult(FlowChunkPolicy(model.eval(), stats, metadata), history, snapshots)
