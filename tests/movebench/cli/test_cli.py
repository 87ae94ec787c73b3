"""The ``movebench`` command line: one module per subcommand, a parser that starts no simulator."""
from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from movebench.cli import SUBCOMMANDS, build_parser
from movebench.cli.common import parse_env_ids

ROOT = Path(__file__).resolve().parents[3]


def test_every_subcommand_is_a_module_with_add_parser_and_run():
    assert list(SUBCOMMANDS) == ["demos", "replay", "eval", "report", "pack", "ablate", "train", "video", "export-lerobot",
                                 "quickstart"]
    for name, module in SUBCOMMANDS.items():
        mod = importlib.import_module(module)
        assert callable(mod.add_parser) and callable(mod.run), name
        assert module == f"movebench.cli.{name.replace('-', '_')}"


def test_help_lists_every_subcommand():
    out = subprocess.run([sys.executable, "-m", "movebench.cli", "--help"], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    for name in SUBCOMMANDS:
        assert name in out.stdout


def test_quickstart_defaults_are_the_readme_job():
    args = build_parser().parse_args(["quickstart"])
    assert (args.out, args.envs, args.trials, args.workers) == ("runs/demo", "Static,MovingHard,AccelHard,Teleport", 10, 2)
    from movebench.cli.quickstart import run

    assert importlib.import_module(SUBCOMMANDS[args.command]).run is run


def test_parse_env_ids():
    assert parse_env_ids("MovingHard,MoveBench-Teleport-v1") == ["MoveBench-MovingHard-v1", "MoveBench-Teleport-v1"]
    assert len(parse_env_ids("all")) == 10
    with pytest.raises(SystemExit, match=r"--envs: unknown environment 'Sideways'"):
        parse_env_ids("Static,Sideways")


@pytest.mark.sim
@pytest.mark.parametrize(("flags", "message"), [
    (["--velocity", "oracle:sigma_v=-1"], "movebench eval: --velocity: sigma_v: expected a finite value >= 0"),
    (["--velocity", "oracle:foo=1"], "movebench eval: --velocity: unknown parameter in 'oracle:foo=1'"),
    (["--velocity", "kalman"], "movebench eval: --velocity: expected 'oracle[:k=v,...]'"),
    (["--policy", "bc:/nonexistent"], "movebench eval: --policy: 'bc:/nonexistent': no checkpoint folder"),
    (["--policy", "bc:docs"], "movebench eval: --policy: 'bc:docs': policy checkpoint docs: missing policy.json"),
    (["--policy", "bc"], "movebench eval: --policy: expected 'scripted', 'bc:PATH', 'lerobot:PATH' or 'py:MODULE:FACTORY'"),
    (["--delay", "-1"], "movebench eval: --delay: expected an int >= 0 (env steps), got -1"),
    (["--seed-offset", "-3"], "movebench eval: --seed-offset: expected an int >= 0, got -3"),
    (["--trials", "0"], "movebench eval: --trials: expected an int >= 1, got 0"),
    (["--max-steps", "0"], "movebench eval: --max-steps: expected an int >= 1 (env steps), got 0"),
    (["--ppc", "lam=-1"], "movebench eval: --ppc: config.lam: expected a finite number > 0"),
    (["--workers", "0"], "--workers: expected an int >= 1, got 0"),
    (["--policy", "scripted", "--wrappers", "open_loop,bid"],
     "movebench eval: --wrappers: bid: policy: BID needs a stochastic policy with sample_chunks"),
    (["--policy", "scripted", "--wrappers", "rtc"],
     "movebench eval: --wrappers: rtc: policy: RTC needs a flow-matching chunk policy"),
    (["--async", "chunk_size_threshold=x"],
     "movebench eval: --async: async_blend option chunk_size_threshold: expected a float, got 'x'"),
    (["--rtc", "nope=1"], "movebench eval: --rtc: rtc options: 'nope' is not an option"),
    (["--feed-forward", "catch_up=maybe"], "movebench eval: --feed-forward: feed_forward option catch_up: expected a bool"),
])
def test_a_bad_eval_flag_ends_in_one_line_naming_it(tmp_path, flags, message):
    from movebench.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["eval", "--envs", "Static", "--trials", "1", "--out", str(tmp_path / "runs"), *flags])
    text = str(exc.value.code)
    assert text.startswith(message) and "\n" not in text
    assert not (tmp_path / "runs").exists()  # refused before anything ran


@pytest.mark.sim
def test_resuming_a_folder_of_another_configuration_names_out(tmp_path):
    from movebench.cli import main

    out = str(tmp_path / "runs")
    base = ["eval", "--envs", "Static", "--trials", "1", "--wrappers", "open_loop", "--max-steps", "5", "--quiet"]
    assert main([*base, "--out", out]) == 0
    with pytest.raises(SystemExit) as exc:
        main([*base, "--delay", "1", "--out", out])
    text = str(exc.value.code)
    assert text.startswith("movebench eval: --out: ") and "refusing to resume" in text and "\n" not in text


@pytest.mark.parametrize(("argv", "message"), [
    (["demos", "--envs", "Static", "--count", "0", "--out", "OUT"], "movebench demos: --count: expected an int >= 1"),
    (["demos", "--envs", "Static", "--count", "1", "--workers", "0", "--out", "OUT"],
     "movebench demos: --workers: expected an int >= 1"),
    (["replay", "OUT/none.h5"], "movebench replay: traj_path: no such file"),
    (["quickstart", "--trials", "0", "--out", "OUT"], "movebench quickstart: --trials: expected an int >= 1"),
    (["train", "--demos", "docs", "--out", "OUT", "--epochs", "0"], "movebench train: --epochs: expected an int >= 1"),
    (["train", "--demos", "docs", "--out", "OUT", "--chunk-size", "0"], "movebench train: --chunk-size: "),
    (["report", "--results", "OUT/none"], "--results: "),
])
def test_a_bad_flag_of_any_subcommand_ends_in_one_line_naming_it(tmp_path, argv, message):
    from movebench.cli import main

    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        main([a.replace("OUT", str(out)) for a in argv])
    text = str(exc.value.code)
    assert text.startswith(message) and "\n" not in text
    assert not out.exists()


@pytest.mark.parametrize("argv", [["replay", "--help"], ["replay"]])
def test_replay_help_shows_its_own_and_maniskills_options(argv, capsys):
    from movebench.cli import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code in (0, None)
    out = capsys.readouterr().out
    assert out.startswith("movebench replay TRAJ_PATH [options]") and "--count" in out  # a ManiSkill option


def test_spec_error_survives_pickling():
    """Worker processes send it back to the driver (a worker that cannot load the policy)."""
    import pickle

    from movebench.evaluation.spec import SpecError

    err = pickle.loads(pickle.dumps(SpecError("delay_steps", "expected an int >= 0 (env steps), got -1")))
    assert (err.field, err.message, str(err)) == ("delay_steps", "expected an int >= 0 (env steps), got -1",
                                                  "delay_steps: expected an int >= 0 (env steps), got -1")
