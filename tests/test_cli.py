import json
import subprocess
import sys

import cv2
import pytest

from pipelines.cli import main


def _last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def test_eval_reports_outcome_counts_as_json(capsys):
    assert main(["eval", "--peg", "round,hexagon", "--episodes", "2", "--seed", "3", "--json", "--quiet"]) == 0
    result = _last_json(capsys.readouterr().out)
    assert set(result["pegs"]) == {"round", "hexagon"}
    for summary in result["pegs"].values():
        counts = [summary[k] for k in ("completed", "inserted", "touched", "failed")]
        assert sum(counts) == summary["episodes"] == 2
        assert summary["completion_rate"] == summary["completed"] / 2
        assert 0.0 < summary["reward_percent_mean"] <= 100.0
    assert result["overall"]["episodes"] == 4


def test_eval_is_the_same_with_two_workers(capsys):
    args = ["eval", "--peg", "triangle", "--episodes", "2", "--seed", "5", "--json", "--quiet"]
    main(args)
    one = _last_json(capsys.readouterr().out)
    main(args + ["--workers", "2"])
    two = _last_json(capsys.readouterr().out)
    assert one["pegs"] == two["pegs"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["eval", "--peg", "star"], "unknown peg 'star'; choose from: all, round, square"),
        (["eval", "--episodes", "0"], "--episodes: expected a whole number >= 1, got 0"),
        (["eval", "--clearance-mm", "-2"], "--clearance-mm: expected a finite number > 0, got -2"),
        (["eval", "--policy", "greedy"], "invalid choice: 'greedy'"),
        (["eval", "--occlude", "50:10"], "expected 0 <= START < END"),
    ],
)
def test_bad_arguments_exit_2_naming_the_value(capsys, argv, message):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_bad_config_value_exits_2_with_json_error(capsys):
    assert main(["eval", "--clearance-mm", "25", "--episodes", "1", "--json", "--quiet"]) == 2
    captured = capsys.readouterr()
    assert "clearance_mm must be a number in [0, 20], got 25.0" in captured.err
    assert "clearance_mm" in _last_json(captured.out)["error"]


def test_render_writes_rgb_over_depth(tmp_path, capsys):
    out = tmp_path / "cell.png"
    assert main(["render", "--peg", "square,round", "--out", str(out), "--image-size", "48", "--json"]) == 0
    image = cv2.imread(str(out))
    assert image.shape == (96, 96, 3)  # two pegs side by side; RGB above depth
    assert _last_json(capsys.readouterr().out)["width"] == 96
    assert main(["render", "--out", str(tmp_path / "cell.jpg")]) == 2


def test_bench_env_reports_both_rates_and_their_ratio():
    proc = subprocess.run([sys.executable, "-m", "pipelines.cli", "bench", "env", "--steps", "15",
                           "--repeats", "1", "--image-size", "32", "--json"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    result = _last_json(proc.stdout)
    assert result["steps_per_run"] == 15
    assert result["env_steps_per_s"] > 0 and result["floor_steps_per_s"] > 0
    # one pair: the ratio of times is the ratio of rates
    assert result["env_over_floor"] == pytest.approx(result["floor_steps_per_s"] / result["env_steps_per_s"],
                                                     abs=0.01)


def test_the_parser_is_built_without_torch():
    """`vt --help` and every command's --help build the parser without importing torch (3.2 s -> 0.75 s here):
    the choices come from light modules (vtmodels.names, vtdata.policies)."""
    import subprocess
    import sys

    code = ("import sys; from pipelines.cli import build_parser; build_parser(); "
            "print(sorted(m for m in ('torch', 'lerobot', 'vtmodels.model') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_run_help_names_every_shipped_spec(capsys):
    """`vt run --help` lists the specs a bare name finds (pipelines/*.yaml), not a list written once by hand."""
    from pathlib import Path

    import pipelines

    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    shipped = sorted(p.stem for p in Path(pipelines.__file__).parent.glob("*.yaml"))
    assert len(shipped) >= 8
    assert ", ".join(shipped) in text
