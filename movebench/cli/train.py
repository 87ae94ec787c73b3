"""``movebench train``: train a learned chunk policy on demonstrations.

    movebench train --demos demos/ --out runs/bc --epochs 150
    movebench train --arch flow --demos demos/ --out runs/flow     (resumes from runs/flow/train_state.pt)
    python -m movebench.cli.train --demos demos/MoveBench-Static-v1.h5 --out runs/bc \\
        --eval-envs Static,MovingEasy --eval-seeds 20

``--arch bc`` (default): the CVAE, :func:`movebench.policies.training.train_policy`;
``--arch flow``: the flow-matching policy, :func:`movebench.policies.flow_training.train_flow_policy`.
The optional closed-loop check after it is :func:`movebench.evaluation.rollout.evaluate`.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

from movebench.cli.common import parse_env_ids
from movebench.evaluation.rollout import evaluate
from movebench.policies.bc import BCConfig
from movebench.policies.flow import FlowConfig
from movebench.policies.flow_training import (
    FLOW_CURVES,
    FLOW_LOSS_LABEL,
    TRAIN_STATE_FILE,
    FlowTrainConfig,
    TrainStateError,
    train_flow_policy,
)
from movebench.policies.training import (
    POLICY_DIR,
    SUMMARY_JSON,
    WEAK_POLICY_DIR,
    TrainConfig,
    demo_files,
    load_episodes,
    train_policy,
    write_curve,
)

#: ``--arch`` values: the CVAE (behaviour cloning, default) and the flow-matching policy.
ARCHS = ("bc", "flow")
#: Flags of one architecture only (dest -> arch); given with the other, they are refused.
_ARCH_ONLY = {"decoder_layers": "bc", "latent_dim": "bc", "kl_weight": "bc",
              "blocks": "flow", "flow_steps": "flow", "noise_scale": "flow"}


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Declare the ``train`` subcommand on ``subparsers`` (``movebench train``); returns it."""
    p = subparsers.add_parser("train", help="behaviour-clone the learned chunk policy on demonstrations")
    _add_arguments(p)
    return p


def _add_arguments(p: argparse.ArgumentParser) -> None:
    d, tc, fd, ftc = BCConfig(), TrainConfig(), FlowConfig(), FlowTrainConfig()
    p.add_argument("--arch", choices=ARCHS, default="bc",
                   help="bc: the CVAE (default); flow: the flow-matching chunk policy (RTC's hook)")
    p.add_argument("--demos", nargs="+", required=True, help="trajectory .h5 files or folders of them")
    p.add_argument("--out", required=True, help="output folder (policy/, training_curve.*, train_summary.json; "
                                                "flow: train_state.pt, from which a rerun resumes)")
    p.add_argument("--epochs", type=int, default=None, help=f"default {tc.epochs} (bc), {ftc.epochs} (flow)")
    p.add_argument("--batch-size", type=int, default=tc.batch_size)
    p.add_argument("--lr", type=float, default=tc.lr, help="initial Adam learning rate")
    p.add_argument("--weight-decay", type=float, default=tc.weight_decay)
    p.add_argument("--kl-weight", type=float, default=None, help=f"bc only (default {tc.kl_weight})")
    p.add_argument("--val-fraction", type=float, default=tc.val_fraction, help="share of episodes held out")
    p.add_argument("--seed", type=int, default=tc.seed)
    p.add_argument("--threads", type=int, default=tc.threads, help="torch CPU threads")
    p.add_argument("--chunk-size", type=int, default=d.chunk_size, help="T_policy rows per chunk")
    p.add_argument("--hidden-dim", type=int, default=None,
                   help=f"default {d.hidden_dim} (bc), {fd.hidden_dim} (flow)")
    p.add_argument("--decoder-layers", type=int, default=None, help=f"bc only (default {d.decoder_layers})")
    p.add_argument("--latent-dim", type=int, default=None, help=f"bc only (default {d.latent_dim})")
    p.add_argument("--blocks", type=int, default=None, help=f"flow only: residual blocks (default {fd.blocks})")
    p.add_argument("--flow-steps", type=int, default=None,
                   help=f"flow only: Euler steps per sample (default {fd.flow_steps})")
    p.add_argument("--noise-scale", type=float, default=None,
                   help=f"flow only: sampling temperature x_0 = scale * eps (default {fd.noise_scale}; "
                        f"saved in policy.json, which may be edited later)")
    p.add_argument("--use-velocity", action="store_true",
                   help="feed the object's reported velocity (off: a single-frame policy cannot see motion)")
    p.add_argument("--no-instruction", action="store_true", help="do not feed the object identity")
    p.add_argument("--absolute-position", action="store_true",
                   help="also feed absolute TCP/object xy and joint positions (off: translation-invariant inputs)")
    p.add_argument("--weak-epoch", type=int, default=None,
                   help="also save the policy after this epoch to policy_weak/ (BID's weak policy); "
                        "default epochs // 10, 0 = none")
    p.add_argument("--eval-envs", default="", help="after training, roll out on these envs (e.g. Static,MovingEasy)")
    p.add_argument("--eval-seeds", type=int, default=20, help="evaluation seeds 0..N-1 per env")
    p.add_argument("--eval-horizon", type=int, default=10, help="rows executed per chunk (open loop)")
    p.add_argument("--eval-delay", type=int, default=0, help="inference latency in env steps")
    p.add_argument("--quiet", action="store_true")


#: Config fields whose flag is not ``--field-name``.
_FIELD_FLAGS = {"use_instruction": "--no-instruction"}


def _flag_message(message: str) -> str:
    """``"TrainConfig.epochs: expected ..."`` -> ``"--epochs: expected ..."`` (the flag the user typed)."""
    m = re.match(r"(?:TrainConfig|BCConfig|FlowTrainConfig|FlowConfig)\.(\w+): ", message)
    if m is None:
        return message
    field = m.group(1)
    return f"{_FIELD_FLAGS.get(field, '--' + field.replace('_', '-'))}: {message[m.end():]}"


def _configs(args: argparse.Namespace) -> tuple[Any, Any]:
    """The (model config, training config) of ``--arch`` from the flags (unset flags: the defaults)."""
    for dest, arch in _ARCH_ONLY.items():
        if getattr(args, dest) is not None and args.arch != arch:
            raise ValueError(f"TrainConfig.{dest}: only for --arch {arch} (got --arch {args.arch})")
    inputs = {"use_velocity": args.use_velocity, "use_instruction": not args.no_instruction,
              "absolute_position": args.absolute_position}
    opt = {"batch_size": args.batch_size, "lr": args.lr, "weight_decay": args.weight_decay,
           "val_fraction": args.val_fraction, "seed": args.seed, "threads": args.threads}
    given = {k: getattr(args, k) for k in ("hidden_dim", "decoder_layers", "latent_dim", "blocks", "flow_steps",
                                           "noise_scale") if getattr(args, k) is not None}
    if args.arch == "flow":
        config: Any = FlowConfig(chunk_size=args.chunk_size, **given, **inputs)
        epochs = FlowTrainConfig().epochs if args.epochs is None else args.epochs
        return config, FlowTrainConfig(epochs=epochs, **opt)
    config = BCConfig(chunk_size=args.chunk_size, **given, **inputs)
    extra = {} if args.kl_weight is None else {"kl_weight": args.kl_weight}
    return config, TrainConfig(epochs=TrainConfig().epochs if args.epochs is None else args.epochs, **opt, **extra)


def run(args: argparse.Namespace) -> int:
    """Run the ``train`` subcommand from parsed arguments; returns the exit code."""
    log = None if args.quiet else print
    try:
        config, tc = _configs(args)
        episodes = load_episodes(args.demos)
    except ValueError as e:
        raise SystemExit(f"movebench train: {_flag_message(str(e))}") from None
    out = Path(args.out)
    weak_epoch = args.weak_epoch if args.weak_epoch is not None else max(1, tc.epochs // 10)
    snapshot_epochs = [weak_epoch] if weak_epoch > 0 else []
    if args.arch == "flow":
        out.mkdir(parents=True, exist_ok=True)
        try:
            result: Any = train_flow_policy(episodes, config, tc, snapshot_epochs=snapshot_epochs,
                                            state_path=out / TRAIN_STATE_FILE, log=log)
        except TrainStateError as e:
            raise SystemExit(f"movebench train: {e}") from None
        curve_kw: dict[str, Any] = {"curves": FLOW_CURVES, "loss_label": FLOW_LOSS_LABEL,
                    "default_title": "flow-matching chunk policy training"}
    else:
        result = train_policy(episodes, config, tc, snapshot_epochs=snapshot_epochs, log=log)
        curve_kw = {}
    policy, history = result.policy, result.history
    policy.metadata["demos"] = [str(p) for p in demo_files(args.demos)]
    for epoch, early in result.snapshots.items():
        early.save(out / WEAK_POLICY_DIR)
        policy.metadata["weak_policy"] = {"dir": str(out / WEAK_POLICY_DIR), "epoch": epoch}
    policy_dir = policy.save(out / POLICY_DIR)
    csv_path, png_path = write_curve(history, out, title=_curve_title(policy.metadata, args.arch), **curve_kw)
    summary: dict[str, Any] = {"config": asdict(config), "train_config": asdict(tc),
                               **{k: v for k, v in policy.metadata.items() if k not in ("train_config",)},
                               "policy_dir": str(policy_dir), "curve_csv": str(csv_path), "curve_png": str(png_path)}
    if args.eval_envs:
        summary["evaluation"] = evaluate(policy, parse_env_ids(args.eval_envs, flag="--eval-envs"), args.eval_seeds,
                                         horizon=args.eval_horizon, delay_steps=args.eval_delay, log=log)
    (out / SUMMARY_JSON).write_text(json.dumps(summary, indent=1))
    if log:
        log(f"policy -> {policy_dir}; curve -> {png_path}; summary -> {out / SUMMARY_JSON}")
    return 0


def _curve_title(meta: dict[str, Any], arch: str = "bc") -> str:
    envs = ", ".join(e.removeprefix("MoveBench-").removesuffix("-v1") for e in meta["envs"])
    name = "BC chunk policy" if arch == "bc" else "Flow-matching chunk policy"
    return f"{name}: {meta['episodes']} demos ({envs}), {meta['parameters']:,} parameters"


def main(argv: list[str] | None = None) -> int:
    """``python -m movebench.cli.train ...`` (the same arguments as ``movebench train``)."""
    p = argparse.ArgumentParser(prog="movebench train", description=__doc__.splitlines()[0])
    _add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
