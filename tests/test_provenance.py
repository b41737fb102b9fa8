"""Provenance that survives LeRobot's own tools: `push_to_hub` and `lerobot-edit-dataset` merge.

- The card and `meta/viva.json` record the resolved config and the sha256 of each source file.
- `push_to_hub` runs lerobot's own `LeRobotDataset.push_to_hub`, intercepted at the hub boundary
  (this machine cannot reach the hub): HfApi's `create_repo` / `upload_folder` / tag calls, the
  card's `upload_file` and the card validation request are replaced by recorders, and the test
  reads what would be uploaded, in order, the last README.md being what the hub would show.
- A merge by lerobot-edit-dataset's own function (`edit_dataset`, what the command runs) drops
  `meta/viva.json`; `viva-eval-value` says which metrics it cannot compute and why;
  `viva-merge-meta` rebuilds it from the parts and the metrics come back.
"""

from __future__ import annotations

import fnmatch
import json
import shutil
from pathlib import Path

import pytest
from huggingface_hub import DatasetCard, HfApi
from test_convert_mazes import write_d4rl

from viva_lerobot.data.index import dataset_fingerprint
from viva_lerobot.data.merge import meta_problem
from viva_lerobot.data.card import push_to_hub, read_viva_meta
from viva_lerobot.errors import VivaError
from viva_lerobot.provenance import file_sha256
from viva_lerobot.scripts.convert import main as convert_main
from viva_lerobot.scripts.eval_value import main as eval_main
from viva_lerobot.scripts.merge_meta import main as merge_meta_main


@pytest.fixture(scope="module")
def d4rl_dataset(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("prov")
    src = tmp / "antmaze.hdf5"
    write_d4rl(src)
    root = tmp / "am"
    convert_main(["--source.type=d4rl_maze", f"--source.path={src}", "--source.corrupt=true", "--dataset.repo_id=me/am",
                  f"--dataset.root={root}", "--progress=false"])
    return src, root


def test_card_and_meta_record_resolved_config_and_source_hashes(d4rl_dataset):
    src, root = d4rl_dataset
    meta = read_viva_meta(root)
    digest = file_sha256(src)
    assert meta["source_sha256"] == {str(src.resolve()): digest}
    cfg = meta["config"]  # every field, defaults included, not only what the command line set
    assert cfg["source"]["type"] == "d4rl_maze" and cfg["source"]["corrupt"] is True
    assert cfg["source"]["path"] == str(src) and "corrupt_radius" in cfg["source"] and cfg["overwrite"] is False
    card = (root / "README.md").read_text()
    assert f"sha256 `{digest}`" in card and "## Resolved config" in card and '"corrupt_radius"' in card


class HubRecorder:
    """Stands in for the hub: records every call lerobot's push makes and the files it would send."""

    def __init__(self, monkeypatch):
        from huggingface_hub import repocard

        self.calls: list[tuple[str, dict]] = []
        rec = self

        def record(name):
            def fn(self_or_none=None, *args, **kwargs):
                rec.calls.append((name, kwargs))
                return f"https://huggingface.co/{name}"
            return fn

        def create_repo(api, repo_id, **kwargs):
            from huggingface_hub import RepoUrl

            rec.calls.append(("create_repo", {"repo_id": repo_id, **kwargs}))
            return RepoUrl(f"https://huggingface.co/datasets/{repo_id}")

        def upload_folder(api, *, folder_path, ignore_patterns=None, allow_patterns=None, **kwargs):
            files = {}
            for p in Path(folder_path).rglob("*"):
                rel = p.relative_to(folder_path).as_posix()
                if p.is_file() and not any(fnmatch.fnmatch(rel, pat + "*") for pat in ignore_patterns or []):
                    files[rel] = p.read_bytes()
            rec.calls.append(("upload_folder", {"files": files, **kwargs}))
            return "https://huggingface.co/commit/1"

        def upload_file(*, path_or_fileobj, path_in_repo, **kwargs):
            rec.calls.append(("upload_file", {"path_in_repo": path_in_repo, "content": Path(path_or_fileobj).read_bytes(),
                                              **kwargs}))
            return "https://huggingface.co/commit/2"

        monkeypatch.setattr(HfApi, "create_repo", create_repo)
        monkeypatch.setattr(HfApi, "upload_folder", upload_folder)
        monkeypatch.setattr(HfApi, "create_tag", record("create_tag"))
        monkeypatch.setattr(HfApi, "delete_tag", record("delete_tag"))
        monkeypatch.setattr(repocard, "upload_file", upload_file)
        # The card's validation is a request to huggingface.co/api/validate-yaml: parse it locally instead.
        monkeypatch.setattr(repocard.RepoCard, "validate", lambda card, repo_type=None: rec.calls.append(
            ("validate", {"yaml": card.data.to_dict()})))

    def published(self, path: str) -> bytes:
        """The last version of `path` sent, as the hub would hold it after the push."""
        out = None
        for name, kw in self.calls:
            if name == "upload_folder" and path in kw["files"]:
                out = kw["files"][path]
            if name == "upload_file" and kw["path_in_repo"] == path:
                out = kw["content"]
        return out


def test_push_to_hub_publishes_lerobots_card_with_the_provenance_in_it(d4rl_dataset, monkeypatch):
    src, root = d4rl_dataset
    hub = HubRecorder(monkeypatch)
    push_to_hub(root, "me/am")
    names = [n for n, _ in hub.calls]
    assert names[:2] == ["create_repo", "upload_folder"] and "upload_file" in names  # lerobot's own order
    assert names.index("upload_file") > names.index("upload_folder")  # lerobot's card replaces README.md last
    card = DatasetCard(hub.published("README.md").decode())
    data = card.data.to_dict()
    assert data["license"] == "apache-2.0" and {"LeRobot", "viva-lerobot"} <= set(data["tags"])
    text = card.text
    assert "This dataset was created using [LeRobot]" in text and "meta/info.json" in text  # lerobot's card...
    assert f"sha256 `{file_sha256(src)}`" in text and "## Provenance" in text  # ...with the provenance in it
    assert "## Resolved config" in text and "d4rl_maze" in text
    assert json.loads(hub.published("meta/viva.json")) == read_viva_meta(root)


@pytest.fixture(scope="module")
def merged(tmp_path_factory):
    """Two converted PointMaze-Medium datasets (corrupted alike) merged by lerobot-edit-dataset's function."""
    from lerobot.scripts.lerobot_edit_dataset import EditDatasetConfig, MergeConfig, edit_dataset

    tmp = tmp_path_factory.mktemp("merge")
    parts = []
    for seed, n in ((0, 3), (1, 2)):
        root = tmp / f"pm{seed}"
        convert_main(["--source.type=pointmaze", f"--source.episodes={n}", "--source.episode_length=30",
                      "--source.corrupt=true", f"--source.seed={seed}", f"--dataset.repo_id=me/pm{seed}", f"--dataset.root={root}",
                      "--progress=false"])
        parts.append(root)
    out = tmp / "merged"
    edit_dataset(EditDatasetConfig(operation=MergeConfig(repo_ids=["me/pm0", "me/pm1"], roots=[str(p) for p in parts]),
                                   new_repo_id="me/pm_merged", new_root=str(out)))
    return parts, out


def _eval(value, root, out) -> dict:
    eval_main([f"--value.path={value}", f"--dataset.root={root}", f"--output_dir={out}", "--num_pairs=100"])
    return json.loads((out / "value_metrics.json").read_text())


def test_merge_then_eval_says_why_then_rebuild_brings_metrics_back(merged, pointmaze_value, tmp_path, capsys):
    parts, root = merged
    value = shutil.copytree(pointmaze_value, tmp_path / "value")
    assert not (root / "meta" / "viva.json").exists()  # what lerobot's merge leaves
    m = _eval(value, root, tmp_path / "e1")
    assert "spearman_all" not in m and "spearman_removed" not in m
    for key in ("spearman_all", "spearman_removed", "value_heatmap.png"):
        assert "no meta/viva.json" in m["not_computed"][key] and "viva-merge-meta" in m["not_computed"][key]
    assert "not computed: spearman_all:" in capsys.readouterr().out
    assert "not computed" in (value / "README.md").read_text()  # the card says so too

    merge_meta_main([f"--dataset.root={root}", f"--parts=[{parts[0]},{parts[1]}]"])
    meta = read_viva_meta(root)
    assert meta["episodes"] == 5 and meta["frames"] == 150 and meta["extra_conflicts"] == {}
    assert [(p["root"], p["episodes"], p["frames"], p["fingerprint"]) for p in meta["merged_from"]] == [
        (str(parts[0]), [0, 3], [0, 90], dataset_fingerprint(parts[0])),
        (str(parts[1]), [3, 5], [90, 150], dataset_fingerprint(parts[1]))]
    corr = [read_viva_meta(p)["extra"]["corruption"] for p in parts]
    assert meta["extra"]["maze"] == "medium" and meta["extra"]["corruption"]["goal"] == corr[0]["goal"]
    assert meta["extra"]["corruption"]["kept_episodes"] == corr[0]["kept_episodes"] + corr[1]["kept_episodes"]
    assert "## Merged from" in (root / "README.md").read_text()
    m = _eval(value, root, tmp_path / "e2")
    assert m["not_computed"] == {} and -1 <= m["spearman_all"] <= 1 and -1 <= m["spearman_removed"] <= 1


def test_merge_meta_refuses_wrong_parts_and_reports_what_cannot_merge(merged, pointmaze_value, tmp_path):
    parts, root = merged
    with pytest.raises(VivaError, match="is not the merge of"):
        from viva_lerobot.data.merge import rebuild_merged_meta

        rebuild_merged_meta(root, [parts[1], parts[0]])  # the wrong order
    # A part from another maze: lerobot merges it (same features); the maze entry cannot be merged.
    from lerobot.scripts.lerobot_edit_dataset import EditDatasetConfig, MergeConfig, edit_dataset

    umaze = tmp_path / "pm_umaze"
    convert_main(["--source.type=pointmaze", "--source.maze=umaze", "--source.episodes=2", "--source.episode_length=20",
                  "--dataset.repo_id=me/umaze", f"--dataset.root={umaze}", "--progress=false"])
    mixed = tmp_path / "mixed"
    edit_dataset(EditDatasetConfig(operation=MergeConfig(repo_ids=["me/pm0", "me/umaze"], roots=[str(parts[0]), str(umaze)]),
                                   new_repo_id="me/mixed", new_root=str(mixed)))
    meta = merge_meta_main_summary(mixed, [parts[0], umaze])
    assert "maze" in meta["extra_conflicts"] and "medium" in meta["extra_conflicts"]["maze"]
    assert "umaze" in meta["extra_conflicts"]["maze"]
    m = _eval(shutil.copytree(pointmaze_value, tmp_path / "value"), mixed, tmp_path / "e")
    assert m["not_computed"]["spearman_all"].startswith("the merged parts do not share one maze")
    # A meta/viva.json left from before an edit is detected by its counts.
    stale = tmp_path / "stale"
    shutil.copytree(mixed, stale)
    shutil.copyfile(parts[0] / "meta" / "viva.json", stale / "meta" / "viva.json")
    assert "left from before the dataset was edited" in meta_problem(stale)


def merge_meta_main_summary(root, parts):
    merge_meta_main([f"--dataset.root={root}", f"--parts=[{','.join(map(str, parts))}]"])
    return read_viva_meta(root)
