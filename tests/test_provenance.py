"""Records that read the same on any machine: portable paths, committed code for the repository's results."""

import pytest

from vtdata.provenance import REPOSITORY, DirtyCodeError, portable_path, portable_reference, require_committed


def test_portable_paths_name_no_machine_path(tmp_path, monkeypatch):
    monkeypatch.setenv("VT_HOME", str(tmp_path / "home"))
    assert portable_path(REPOSITORY / "results" / "ablation" / "comparison.json") == "results/ablation/comparison.json"
    assert portable_path(tmp_path / "home" / "datasets" / "pegs" / "v1") == "$VT_HOME/datasets/pegs/v1"
    assert portable_path(tmp_path / "runs" / "ablation") == "<outside the repository>/ablation"
    assert portable_path(tmp_path / "runs" / "ablation" / "stages" / "p", within=tmp_path / "runs" / "ablation",
                         within_label="<outside the repository>/ablation") == "<outside the repository>/ablation/stages/p"
    assert portable_reference("pegs@v1") == "pegs@v1" and portable_reference("hf:me/pegs@v1") == "hf:me/pegs@v1"
    assert portable_reference(tmp_path) == f"<outside the repository>/{tmp_path.name}"


def test_results_need_committed_code():
    clean = {"package": "0.1.0", "git_commit": "a" * 40, "git_dirty": False}
    require_committed("x", {"vt compare": clean, "pol-all": clean})
    with pytest.raises(DirtyCodeError, match=r"pol-all \(git aaaaaaaaaaaa, uncommitted changes\).*Commit the code"):
        require_committed("vt compare into results/x", {"vt compare": clean, "pol-all": {**clean, "git_dirty": True}})
    with pytest.raises(DirtyCodeError, match="git none"):
        require_committed("x", {"eval": {"package": "0.1.0", "git_commit": None, "git_dirty": None}})
