"""The model card of a value: written by `viva-train` into `<output_dir>/final/`, kept by
`save_pretrained` and `push_to_hub`, updated by `viva-eval-value` with its metrics.

`push_to_hub` is intercepted at the hub boundary (this machine cannot reach the hub): HfApi's
`create_repo` and `upload_folder` are replaced, and the folder the mixin would upload is read.
"""

from __future__ import annotations

import json
import shutil

import pytest
from conftest import ROOT
from huggingface_hub import HfApi, ModelCard

from viva_lerobot.data.index import dataset_fingerprint
from viva_lerobot.icvf.model import ICVFValue
from viva_lerobot.provenance import file_sha256

RECIPE = ROOT / "recipes" / "icvf_pointmaze_corrupt.yaml"


@pytest.fixture
def value_dir(pointmaze_value, tmp_path):
    """A copy of the session's trained value (tests here rewrite its card)."""
    return shutil.copytree(pointmaze_value, tmp_path / "final")


def test_viva_train_writes_the_model_card(value_dir, pointmaze_small):
    card = ModelCard.load(value_dir / "README.md")
    data = card.data.to_dict()
    assert data["library_name"] == "viva-lerobot" and data["datasets"] == ["test/pm_small"]
    assert data["license"] == "apache-2.0"  # the licence the converted dataset's card states
    text = card.text
    assert dataset_fingerprint(pointmaze_small) in text
    assert f"`{RECIPE}` (sha256 `{file_sha256(RECIPE)}`)" in text
    assert "ICVFValue.from_pretrained" in text and "make_reward_model_config('viva_icvf'" in text
    assert "- steps: 6" in text and "Not evaluated yet" in text
    info = json.loads((value_dir / "value_card.json").read_text())
    # The resolved config, not only the recipe's path: recipe values and command-line overrides.
    assert info["config"]["icvf"]["frame_stride"] == 6 and info["config"]["model"]["hidden_dims"] == [32, 32]
    assert info["config"]["steps"] == 6 and info["steps"] == 6
    assert info["datasets"][0]["fingerprint"] == dataset_fingerprint(pointmaze_small)
    assert ICVFValue.from_pretrained(value_dir).card_info == info


def test_save_pretrained_and_push_keep_the_card(value_dir, tmp_path, monkeypatch):
    value = ICVFValue.from_pretrained(value_dir)
    value.save_pretrained(tmp_path / "copy")
    assert json.loads((tmp_path / "copy" / "value_card.json").read_text()) == value.card_info
    assert ModelCard.load(tmp_path / "copy" / "README.md").data.to_dict()["datasets"] == ["test/pm_small"]

    uploaded = {}

    def create_repo(self, repo_id, **kwargs):
        from huggingface_hub import RepoUrl

        return RepoUrl(f"https://huggingface.co/{repo_id}")

    def upload_folder(self, *, repo_id, folder_path, **kwargs):
        uploaded["repo_id"] = repo_id
        uploaded["files"] = {p.name: p.read_bytes() for p in __import__("pathlib").Path(folder_path).rglob("*")
                             if p.is_file()}
        return "https://huggingface.co/commit/x"

    monkeypatch.setattr(HfApi, "create_repo", create_repo)
    monkeypatch.setattr(HfApi, "upload_folder", upload_folder)
    value.push_to_hub("me/pm_value")
    files = uploaded["files"]
    assert uploaded["repo_id"] == "me/pm_value"
    assert {"model.safetensors", "config.json", "README.md", "value_card.json"} <= set(files)
    readme = files["README.md"].decode()
    assert readme.count("# me/pm_value") == 1 and "ICVFValue.from_pretrained('me/pm_value')" in readme
    assert value.card_info["datasets"][0]["fingerprint"] in readme


def test_eval_value_adds_its_metrics_to_the_card(value_dir, pointmaze_small, tmp_path):
    from viva_lerobot.scripts.eval_value import main

    main([f"--value.path={value_dir}", f"--dataset.root={pointmaze_small}", f"--output_dir={tmp_path / 'eval'}",
          "--num_pairs=200"])
    metrics = json.loads((tmp_path / "eval" / "value_metrics.json").read_text())
    assert metrics["not_computed"] == {}
    info = json.loads((value_dir / "value_card.json").read_text())
    ev = info["evaluations"]["dataset test/pm_small"]
    assert ev["metrics"]["spearman_all"] == metrics["spearman_all"]
    assert ev["evaluated_on"]["fingerprint"] == dataset_fingerprint(pointmaze_small)
    for rel in ev["figures"]:
        assert (value_dir / rel).is_file()
    text = (value_dir / "README.md").read_text()
    assert f"`spearman_all`: {metrics['spearman_all']:.3f}" in text and "figures/" in text
    assert "Not evaluated yet" not in text
    # The figures travel with the value: a save elsewhere copies them.
    ICVFValue.from_pretrained(value_dir).save_pretrained(tmp_path / "copy")
    assert all((tmp_path / "copy" / rel).is_file() for rel in ev["figures"])


def test_a_fine_tuned_value_card_names_the_value_it_started_from(pointmaze_value, pointmaze_small, tmp_path):
    from conftest import TINY_STATE_VALUE

    from viva_lerobot.scripts.train import main

    out = tmp_path / "ft"
    main([f"--config_path={RECIPE}", f"--dataset.root={pointmaze_small}", f"--value.path={pointmaze_value}",
          f"--output_dir={out}", *TINY_STATE_VALUE, "--steps=2", "--save_freq=2", "--log_freq=1"])
    info = json.loads((out / "final" / "value_card.json").read_text())
    assert info["steps"] == 2 and info["init_from"]["path"] == str(pointmaze_value)
    assert info["init_from"]["steps"] == 6 and info["init_from"]["datasets"][0]["repo_id"] == "test/pm_small"
    assert f"fine-tuned from `{pointmaze_value}` (6 steps on `test/pm_small`)" in (out / "final" / "README.md").read_text()
