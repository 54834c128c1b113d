"""`vt validate` / `vt inspect`: a good dataset passes, each kind of damage fails the check it should."""

import argparse
import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from vtdata import schema
from vtdata.collect import CollectConfig, collect
from vtdata.labels import AlignmentParams
from vtdata.merge import column_to_numpy, nested_list_array
from vtdata.validate import CHECKS, Report, flow_photometric_ratio, format_report, validate_dataset

CONFIG = CollectConfig(policy="mixed", pegs=("square", "round"), episodes=4, seed=0, max_steps=20, image_size=64,
                       alignment=AlignmentParams(seed=0))
# At 128 px a heuristic 1 cm step moves the arm by about a pixel: enough for the photometric flow test.
BIG = CollectConfig(policy="heuristic", pegs=("round",), episodes=1, seed=1, max_steps=14, image_size=128)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("validate") / "ds"
    collect(CONFIG, out, workers=1)
    return out


@pytest.fixture(scope="module")
def good_report(dataset):
    return validate_dataset(dataset)


@pytest.fixture(scope="module")
def big_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("validate_big") / "ds"
    collect(BIG, out, workers=1)
    return out


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _data_files(root: Path) -> list[Path]:
    return sorted((root / "data").rglob("*.parquet"))


def _rewrite(path: Path, name: str, fn) -> None:
    """Replace one column of a data file by fn(numpy values, table), keeping the file's schema."""
    info = json.loads((path.parents[2] / "meta" / "info.json").read_text())
    table = pq.read_table(path)
    field = table.schema.field(name)
    shape = tuple(info["features"][name]["shape"])
    values = column_to_numpy(table.column(name)).reshape((table.num_rows,) + shape)
    new = np.asarray(fn(values, table)).astype(values.dtype)
    if shape == (1,):
        column = pa.array(new.reshape(-1), field.type)
    else:
        storage = nested_list_array(new)
        column = (pa.ExtensionArray.from_storage(field.type, storage) if isinstance(field.type, pa.ExtensionType)
                  else storage.cast(field.type))
    table = table.set_column(table.schema.get_field_index(name), field, column)
    pq.write_table(table, path)
    assert pq.read_table(path).schema.equals(table.schema, check_metadata=True)


def _statuses(report: Report) -> dict[str, str]:
    return {c.name: c.status for c in report.checks}


# --- the good dataset -------------------------------------------------------------------
def test_good_dataset_passes_every_check(good_report, dataset):
    report = good_report
    assert [c.name for c in report.checks] == list(CHECKS)
    assert report.ok, format_report(report)
    assert report.episodes == 4 and report.frames == 80
    status = _statuses(report)
    for name in ("structure", "schema", "values", "pairs"):
        assert status[name] == "ok", report.check(name).detail
    # 64 px: a 1 cm step moves the arm by half a pixel, too little for the nearest-neighbour warp;
    # the tip test still judges the flow. These short episodes never touch the box.
    flow = report.check("flow")
    assert flow.status in ("ok", "warn")
    assert flow.numbers["parts"]["tip"] == "ok" and flow.numbers["tip_median_error"] < 0.1
    assert flow.numbers["parts"]["zero"] == "ok" and flow.numbers["zero_flow_pairs"] == 0
    assert report.check("contact").status in ("ok", "warn") and report.check("contact").numbers["accuracy"] >= 0.8
    pairs = report.check("pairs").numbers
    assert pairs["share"] >= 0.8 and pairs["aligned"] == pairs["misaligned"]
    assert pairs["outside_episode"] == 0 and pairs["shift_out_of_range"] == 0
    assert report.check("structure").numbers["lerobot_opens"] is True
    text = format_report(report)
    assert all(name in text for name in CHECKS) and "result: OK" in text
    json.dumps(report.to_dict())  # plain JSON


def test_photometric_flow_test_on_larger_images(big_dataset, tmp_path):
    report = validate_dataset(big_dataset, stock_load=False)
    flow = report.check("flow")
    assert flow.status == "ok", flow.detail
    assert flow.numbers["parts"]["photometric"] == "ok"
    assert flow.numbers["photometric_median_ratio"] < 0.8 and flow.numbers["photometric_pairs"] >= 3
    # Every frame's flow replaced by the flow of a frame half an episode away.
    bad = _copy(big_dataset, tmp_path / "other")
    for path in _data_files(bad):
        _rewrite(path, schema.FLOW, lambda f, t: np.roll(f, len(f) // 2, axis=0))
    report = validate_dataset(bad, stock_load=False)
    flow = report.check("flow")
    assert flow.status == "fail" and flow.numbers["parts"]["photometric"] == "fail", flow.detail
    assert flow.numbers["photometric_median_ratio"] > 0.8
    assert [c.name for c in report.failed] == ["flow"]


def test_photometric_ratio_of_a_shifted_texture():
    rng = np.random.default_rng(0)
    img0 = rng.integers(0, 255, (32, 32, 3)).astype(np.uint8)
    img1 = np.roll(img0, 2, axis=1)  # everything moves 2 px to the right
    flow = np.zeros((32, 32, 2), np.float32)
    flow[..., 0] = 2.0
    valid = np.ones((32, 32), bool)
    valid[:, -2:] = False
    ratio, count, with_flow, zero = flow_photometric_ratio(img0, img1, flow, valid)
    assert count == 32 * 30 and with_flow == 0 and zero > 0 and ratio == 0
    wrong = flow[..., ::-1].copy()  # 2 px down instead
    assert flow_photometric_ratio(img0, img1, wrong, valid)[0] > 0.8
    assert np.isnan(flow_photometric_ratio(img0, img1, np.zeros_like(flow), valid)[0])  # nothing moves


# --- broken copies ------------------------------------------------------------------------
def test_feature_removed_from_info_fails_schema(dataset, tmp_path):
    bad = _copy(dataset, tmp_path / "bad")
    info_path = bad / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    del info["features"][schema.FORCE_TORQUE]
    info_path.write_text(json.dumps(info, indent=4))
    report = validate_dataset(bad)
    schema_check = report.check("schema")
    assert schema_check.status == "fail" and schema.FORCE_TORQUE in schema_check.detail
    assert "schema" in [c.name for c in report.failed]


def test_vt_block_without_camera_fails_schema(dataset, tmp_path):
    bad = _copy(dataset, tmp_path / "bad")
    vt_path = bad / "meta" / "vt.json"
    vt = json.loads(vt_path.read_text())
    del vt["camera"]["intrinsics"]
    vt_path.write_text(json.dumps(vt, indent=4))
    report = validate_dataset(bad, stock_load=False)
    assert report.check("schema").status == "fail" and "intrinsics" in report.check("schema").detail


def test_truncated_data_file_fails_structure(dataset, tmp_path):
    bad = _copy(dataset, tmp_path / "bad")
    victim = _data_files(bad)[1]
    data = victim.read_bytes()
    victim.write_bytes(data[: len(data) // 2])
    report = validate_dataset(bad)
    structure = report.check("structure")
    assert structure.status == "fail" and victim.name in structure.detail
    assert not report.ok and report.failed[0].name == "structure"
    # The other episodes are still checked; the unreadable one is named.
    assert "unreadable" in report.check("values").detail
    assert report.check("pairs").status != "fail"


def test_zero_flow_fails_flow(dataset, tmp_path):
    bad = _copy(dataset, tmp_path / "bad")
    for path in _data_files(bad):
        _rewrite(path, schema.FLOW, lambda f, t: np.zeros_like(f))
    report = validate_dataset(bad, stock_load=False)
    flow = report.check("flow")
    assert flow.status == "fail" and flow.numbers["parts"]["zero"] == "fail", flow.detail
    assert flow.numbers["zero_flow_pairs"] == flow.numbers["moving_tip_pairs"] > 0
    assert [c.name for c in report.failed] == ["flow"]


def test_flow_of_another_frame_fails_flow(dataset, tmp_path):
    bad = _copy(dataset, tmp_path / "bad")
    for path in _data_files(bad):
        _rewrite(path, schema.FLOW, lambda f, t: np.roll(f, 5, axis=0))
    report = validate_dataset(bad, stock_load=False)
    flow = report.check("flow")
    assert flow.status == "fail" and flow.numbers["parts"]["tip"] == "fail", flow.detail
    assert flow.numbers["tip_median_error"] > 0.3
    assert [c.name for c in report.failed] == ["flow"]


def test_inverted_contact_labels_fail_contact(dataset, tmp_path):
    bad = _copy(dataset, tmp_path / "bad")
    for path in _data_files(bad):
        _rewrite(path, schema.CONTACT_NEXT, lambda c, t: ~c)
    report = validate_dataset(bad, stock_load=False)
    contact = report.check("contact")
    assert contact.status == "fail" and contact.numbers["accuracy"] < 0.8, contact.detail
    assert [c.name for c in report.failed] == ["contact"]


def test_partners_in_another_episode_fail_pairs(dataset, tmp_path):
    bad = _copy(dataset, tmp_path / "bad")
    first = _data_files(bad)[0]
    length = pq.read_table(first).num_rows
    _rewrite(first, schema.PARTNER, lambda p, t: np.where(p >= 0, p + length, p))  # into episode 1
    report = validate_dataset(bad, stock_load=False)
    pairs = report.check("pairs")
    assert pairs.status == "fail" and pairs.numbers["outside_episode"] == length, pairs.detail
    assert "outside their frame's episode" in pairs.detail
    assert [c.name for c in report.failed] == ["pairs"]


def test_nan_and_out_of_bound_actions_fail_values(dataset, tmp_path):
    bad = _copy(dataset, tmp_path / "bad")
    path = _data_files(bad)[2]

    def spoil(a, t):
        a = a.copy()
        a[3, 0] = np.nan
        a[4, 1] = 0.05
        return a

    _rewrite(path, schema.ACTION, spoil)
    report = validate_dataset(bad, stock_load=False)
    values = report.check("values")
    assert values.status == "fail" and values.numbers["nonfinite"] == {schema.ACTION: 1}, values.detail
    assert "exceeds the cell's bound" in values.detail and "NaN/inf in action (1)" in values.detail
    assert [c.name for c in report.failed] == ["values"]


def test_a_folder_that_is_no_dataset(tmp_path):
    report = validate_dataset(tmp_path)
    assert not report.ok and report.check("structure").status == "fail"
    assert "info.json" in report.check("structure").detail


# --- inspect ---------------------------------------------------------------------------------
def test_inspect_writes_summary_and_figures(dataset, good_report, tmp_path):
    from PIL import Image

    from vtdata.inspect import inspect_dataset

    out = tmp_path / "look"
    result = inspect_dataset(dataset, out, report=good_report)
    files = {k: Path(v) for k, v in result["files"].items()}
    assert set(files) == {"summary", "frames", "ft_traces", "outcomes"}
    assert {p.name for p in out.iterdir()} == {"summary.md", "frames.png", "ft_traces.png", "outcomes.png"}
    for key in ("frames", "ft_traces", "outcomes"):
        with Image.open(files[key]) as image:
            image.verify()
        with Image.open(files[key]) as image:
            w, h = image.size
            assert image.format == "PNG" and 500 <= w <= 3000 and 300 <= h <= 3000, (key, image.size)
            assert len(set(np.asarray(image.convert("L")).reshape(-1)[::97].tolist())) > 5  # not blank
    info = json.loads((dataset / "meta" / "info.json").read_text())
    assert result["episodes"] == info["total_episodes"] == 4 and result["frames"] == info["total_frames"]
    assert sum(result["pegs"].values()) == sum(result["policies"].values()) == 4
    assert sum(result["outcomes"].values()) == 4 and set(result["outcomes"]) == {
        "failed", "touched", "inserted", "completed"}
    summary = files["summary"].read_text()
    assert "**4 episodes, 80 frames**" in summary
    for name in CHECKS:
        assert f"| {name} |" in summary
    assert "min_shift 2" in summary and "on_force 2.0" in summary
    json.dumps(result)


# --- the command line -----------------------------------------------------------------------
def _run(argv):
    from pipelines import inspect_cli

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true")
    common.add_argument("--quiet", action="store_true")
    parser = argparse.ArgumentParser(prog="vt")
    sub = parser.add_subparsers(dest="command", required=True)
    inspect_cli.register(sub, common)
    args = parser.parse_args(argv)
    return args.func(args)


def test_cli_validate_exit_codes_and_refs(dataset, tmp_path, monkeypatch, capsys):
    result = _run(["validate", str(dataset), "--no-lerobot", "--json"])
    assert result["exit_code"] == 0 and result["ok"] and result["command"] == "validate"
    json.dumps(result)
    assert "result: OK" in capsys.readouterr().out

    bad = _copy(dataset, tmp_path / "bad")
    for path in _data_files(bad):
        _rewrite(path, schema.CONTACT_NEXT, lambda c, t: ~c)
    result = _run(["validate", str(bad), "--no-lerobot"])
    assert result["exit_code"] == 1 and result["failed"] == ["contact"]
    out = capsys.readouterr()
    assert "FAIL contact:" in out.out and "FAILED (contact)" in out.err

    with pytest.raises(ValueError, match="no such folder"):
        _run(["validate", str(tmp_path / "missing")])
    monkeypatch.setenv("VT_HOME", str(tmp_path / "home"))
    with pytest.raises(ValueError, match="not in the local store"):
        _run(["validate", "peg@v9"])

    from vtdata.store import LocalStore

    LocalStore().publish(dataset, "peg", "v1")
    result = _run(["validate", "peg@v1", "--no-lerobot", "--quiet"])
    assert result["exit_code"] == 0 and result["source"] == "local"
    assert result["immutable_id"].startswith("sha256:")
    assert capsys.readouterr().out.strip().endswith("peg@v1: OK")


def test_cli_inspect(dataset, tmp_path, capsys):
    result = _run(["inspect", str(dataset), "--out", str(tmp_path / "look"), "--frames", "2", "--traces", "2"])
    assert result["command"] == "inspect" and result["episodes"] == 4
    assert Path(result["files"]["frames"]).is_file()
    assert "4 episodes, 80 frames" in capsys.readouterr().out
    with pytest.raises(ValueError):
        _run(["inspect", str(tmp_path / "missing"), "--out", str(tmp_path / "x")])


def test_min_distance_partners_may_reach_past_max_shift_but_never_too_close(dataset, tmp_path):
    from vtdata.merge import merge_datasets

    far = tmp_path / "far"
    # 4 episodes of 20 frames with a 50 mm rule: many partners must come from beyond the 2..4 step range.
    merge_datasets([dataset], far, alignment=AlignmentParams(min_shift=2, max_shift=4, seed=0,
                                                            min_distance_mm=50.0))
    report = validate_dataset(far, stock_load=False)
    pairs = report.check("pairs")
    shifts = np.abs(column_to_numpy(pa.concat_tables([pq.read_table(f) for f in _data_files(far)])
                                    .column(schema.PARTNER_SHIFT)))
    assert shifts.max() > 4  # the rule's documented fallback was used ...
    assert pairs.status != "fail", pairs.detail  # ... and is not an error
    assert pairs.numbers["closer_than_min_distance"] == 0 and "min distance 50 mm" in pairs.detail
    # partners moved two steps from their frames (at most 2 cm away) break the guarantee: named
    first = _data_files(far)[0]
    n = pq.read_table(first).num_rows
    step = np.where(np.arange(n) < n - 2, 2, -2)
    _rewrite(first, schema.PARTNER, lambda p, t: np.asarray(t.column("index")).reshape(p.shape) + step.reshape(p.shape))
    _rewrite(first, schema.PARTNER_SHIFT, lambda s, t: step.reshape(s.shape))
    pairs = validate_dataset(far, stock_load=False).check("pairs")
    assert pairs.status == "fail" and "closer than min_distance_mm 50" in pairs.detail, pairs.detail
