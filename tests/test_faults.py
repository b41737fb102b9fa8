"""Faults and bad input: what the README's reliability section promises, kept true.

- The precision choice follows the hardware (`auto`), and `no` / `false` mean float32.
- A bad setting of any command is one line and exit 2.
- Fuzzed inputs for every source type that reads files (random bytes, truncations at several
  offsets, wrong shapes and types): each is either converted (the file was still complete) or one
  clean line naming the file, exit 2, with nothing written; never anything else.
- Kills (SIGKILL at a random point, SIGTERM) of conversions and of training, then a rerun: the
  result equals an uninterrupted run, and no debris is left.
- Damaged checkpoints, weights and datasets: one line naming the file; resume falls back to the
  last intact checkpoint; a damaged local dataset never reaches the hub.
- `--overwrite=true` replaces only a dataset or an empty folder.

Counts of the fuzz cases are printed (`pytest tests/test_faults.py -s`) and quoted in the README.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import ROOT, SHARED_DATA

from viva_lerobot import precision as P
from viva_lerobot.errors import VivaError

PY = sys.executable
VIDEOS = SHARED_DATA / "videos"
FUZZ_RESULTS: dict[str, list[str]] = {}  # source type -> outcome per input ("clean", "converted", other)


def _env(**extra) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", HF_HUB_OFFLINE="1", PYTHONPATH=str(ROOT))
    env.update(extra)
    return env


def _cli(module: str, *args: str, timeout: float = 300, env: dict | None = None) -> subprocess.CompletedProcess:
    """The command in a new process (for kills, signals and launchers)."""
    return subprocess.run([PY, "-m", f"viva_lerobot.scripts.{module}", *args], capture_output=True, text=True,
                          timeout=timeout, env=env or _env(), cwd=ROOT)


def _run(module: str, *args: str) -> subprocess.CompletedProcess:
    """The command in this process (no interpreter start per case: the fuzz runs dozens), as a
    CompletedProcess whose stderr holds what it printed and logged; an exception other than the
    command's own exit is recorded as a traceback with exit 1."""
    import contextlib
    import importlib
    import io
    import logging
    import traceback

    main = importlib.import_module(f"viva_lerobot.scripts.{module}").main
    err = io.StringIO()
    handler = logging.StreamHandler(err)
    root = logging.getLogger()
    level = root.level
    root.addHandler(handler)
    root.setLevel(logging.INFO)
    code = 0
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                main(list(args))
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
            except BaseException:  # noqa: BLE001  (anything else is the failure this module looks for)
                traceback.print_exc(file=err)
                code = 1
    finally:
        root.removeHandler(handler)
        root.setLevel(level)
    return subprocess.CompletedProcess([module, *args], code, "", err.getvalue())


def _error_lines(stderr: str, command: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith(f"{command}: error:")]


def _is_clean_error(r: subprocess.CompletedProcess, command: str, must_name: str | None) -> bool:
    """Exit 2, exactly one `<command>: error:` line that names `must_name`, and no traceback."""
    errors = _error_lines(r.stderr, command)
    return (r.returncode == 2 and len(errors) == 1 and "Traceback" not in r.stderr
            and (must_name is None or must_name in errors[0]))


def _leftovers(folder: Path, name: str) -> list[Path]:
    return [p for p in folder.iterdir() if p.name.startswith(f".{name}.")] if folder.is_dir() else []


# --------------------------------------------------------------------------- precision


def test_precision_values_and_their_aliases():
    for v in ("no", "false", False, "FP32", "float32", None):
        assert P.normalize(v) == "no"
    assert P.normalize("bf16") == P.normalize("bfloat16") == "bf16"
    assert P.normalize("auto") == "auto"
    with pytest.raises(VivaError, match="auto.*no.*bf16"):
        P.normalize("maybe")


@pytest.mark.parametrize("flags,expect", [({"avx2", "amx_bf16"}, "bf16"), ({"avx2", "avx512f", "avx512_bf16"}, "bf16"),
                                          ({"avx2", "avx512f"}, "no"), ({"avx2"}, "no")])
def test_auto_picks_bf16_only_on_cpus_with_bf16_instructions(monkeypatch, flags, expect):
    import torch.cpu

    monkeypatch.setattr(P, "cpu_info", lambda: ("Test CPU", frozenset(flags)))
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False)
    chosen = P.resolve("auto", "cpu")
    assert chosen.name == expect
    assert "Test CPU" in chosen.describe() and chosen.describe().startswith(
        "precision: bf16" if expect == "bf16" else "precision: float32")
    assert P.resolve("no", "cpu").name == "no"
    with pytest.raises(VivaError, match="needs a GPU"):
        P.resolve("fp16", "cpu")


def test_auto_on_this_machine_follows_proc_cpuinfo():
    flags = set()
    text = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    for line in text.splitlines():
        if line.startswith("flags"):
            flags = set(line.split(":", 1)[1].split())
            break
    has_bf16 = bool(flags & {"amx_bf16", "avx512_bf16"})
    assert P.resolve("auto", "cpu").is_bf16 == has_bf16


def test_no_recipe_forces_bf16():
    import yaml

    for recipe in sorted((ROOT / "recipes").glob("*.yaml")):
        cfg = yaml.safe_load(recipe.read_text()) or {}
        assert cfg.get("mixed_precision", "auto") == "auto", recipe.name
        assert (cfg.get("agent") or {}).get("precision", "auto") == "auto", recipe.name


def test_train_accepts_no_and_false_and_logs_the_choice(tmp_path, pointmaze_small):
    for value in ("no", "false"):
        out = tmp_path / value
        r = _run("train", f"--dataset.root={pointmaze_small}", f"--output_dir={out}", "--steps=3", "--log_every=3",
                 "--tracker=none", f"--mixed_precision={value}", "--model.type=monolithic", "--model.hidden_dims=[32,32]")
        assert r.returncode == 0, r.stderr[-2000:]
        assert "viva-train precision: float32 (asked for)" in r.stderr
        assert json.loads((out / "metrics.json").read_text())["precision"] == "float32"
    r = _run("train", f"--dataset.root={pointmaze_small}", f"--output_dir={tmp_path / 'auto'}", "--steps=3",
             "--log_every=3", "--tracker=none", "--model.type=monolithic", "--model.hidden_dims=[32,32]")
    assert r.returncode == 0 and "viva-train precision: " in r.stderr and "(auto: " in r.stderr


# --------------------------------------------------------------------------- config errors


@pytest.mark.parametrize("command,args,needle", [
    ("train", ["--icvf.expectile=1.5"], "expectile"),
    ("train", ["--steps=0"], "steps must be positive"),
    ("train", ["--mixed_precision=maybe"], "mixed_precision must be one of"),
    ("train", ["--optimizer.lr=abc"], "optimizer.lr"),
    ("train", ["--no_such_flag=1"], "unrecognized arguments"),
    ("train", ["--config_path=/no/such/recipe.yaml"], "/no/such/recipe.yaml"),
    ("convert", ["--source.type=nosuch"], "nosuch"),
    ("convert", ["--source.type=pointmaze", "--source.episodes=abc"], "source.episodes"),
    ("convert", ["--source.episodes=3"], "needs its type first: add its --<field>.type=<one of pointmaze, d4rl_maze"),
    ("rl", ["--agent.precision=maybe"], "agent.precision"),
    ("rl", ["--method=nosuch", "--output_dir=/tmp/viva-test-nothing"], "--method must be one of"),
    ("eval_value", ["--num_pairs=x"], "num_pairs"),
    ("sweep", ["--seeds=[a]"], "seeds"),
    ("demo", ["--icvf_steps=many"], "icvf_steps"),
])
def test_config_errors_are_one_line_and_exit_2(command, args, needle):
    name = "viva-" + command.replace("_", "-")
    r = _run(command, *args)
    assert _is_clean_error(r, name, needle), f"exit {r.returncode}\n{r.stderr[-3000:]}"
    assert len([line for line in r.stderr.splitlines() if line.strip()]) == 1, r.stderr[-3000:]


def test_a_config_error_in_a_real_process_is_one_line_on_stderr_and_exit_2():
    r = _cli("train", "--icvf.expectile=1.5", timeout=120)
    assert r.returncode == 2 and r.stderr.strip() == "viva-train: error: icvf.expectile must be in (0, 1), got 1.5"


# --------------------------------------------------------------------------- fuzzed source files


def _fuzz_convert(kind: str, tmp_path: Path, source_args: list[str], must_name: str) -> str:
    """Convert; return 'clean' (one-line error naming the input, nothing written), 'converted' (a dataset
    lerobot reads), or a description of anything else."""
    out = tmp_path / f"out_{kind}_{len(FUZZ_RESULTS.get(kind, []))}"
    r = _run("convert", *source_args, f"--root={out}", "--repo_id=fuzz/out", "--progress=false")
    if r.returncode == 0:
        from viva_lerobot.data.local import open_local_dataset

        open_local_dataset(out, "fuzz/out")
        outcome = "converted"
        shutil.rmtree(out)
    elif _is_clean_error(r, "viva-convert", must_name) and not out.exists() and not _leftovers(tmp_path, out.name):
        outcome = "clean"
    else:
        outcome = f"exit {r.returncode}: {r.stderr[-1500:]}"
    FUZZ_RESULTS.setdefault(kind, []).append(outcome)
    return outcome


def _bad_bytes(valid: bytes, rng: np.random.Generator) -> dict[str, bytes]:
    """Random bytes of several sizes, and truncations of a valid file at several offsets."""
    cases = {f"random_{n}": rng.integers(0, 256, n, dtype=np.uint8).tobytes() for n in (1, 100, 20_000)}
    for frac in (0.0005, 0.01, 0.1, 0.5, 0.9):
        cut = max(1, int(len(valid) * frac))
        cases[f"truncated_at_{cut}"] = valid[:cut]
    flipped = bytearray(valid)
    for i in rng.integers(0, len(valid), 64):
        flipped[i] ^= 0xFF
    cases["bytes_flipped"] = bytes(flipped)
    return cases


def _write_d4rl(path: Path, **override) -> None:
    rng = np.random.default_rng(0)
    n = 60
    timeouts = np.zeros(n, bool)
    timeouts[[29, 59]] = True
    data = {"observations": rng.normal(size=(n, 29)).astype(np.float32),
            "actions": rng.uniform(-1, 1, (n, 8)).astype(np.float32), "rewards": np.zeros(n, np.float32),
            "terminals": np.zeros(n, bool), "timeouts": timeouts,
            "infos/goal": np.tile([32.0, 24.0], (n, 1)).astype(np.float32)}
    data.update(override)
    with h5py.File(path, "w") as f:
        for k, v in data.items():
            if v is not None:
                f.create_dataset(k, data=v)


def test_fuzz_d4rl_hdf5(tmp_path):
    rng = np.random.default_rng(1)
    good = tmp_path / "good.hdf5"
    _write_d4rl(good)
    cases = {name: data for name, data in _bad_bytes(good.read_bytes(), rng).items()}
    files = {}
    for name, data in cases.items():
        files[name] = tmp_path / f"{name}.hdf5"
        files[name].write_bytes(data)
    n = 60
    shapes = {
        "obs_1d": {"observations": np.zeros(n, np.float32)},
        "obs_one_column": {"observations": np.zeros((n, 1), np.float32)},
        "actions_short": {"actions": np.zeros((n - 7, 8), np.float32)},
        "actions_3d": {"actions": np.zeros((n, 8, 2), np.float32)},
        "obs_int": {"observations": np.zeros((n, 29), np.int32)},
        "obs_nan": {"observations": np.full((n, 29), np.nan, np.float32)},
        "goal_wrong_width": {"infos/goal": np.zeros((n, 3), np.float32)},
        "no_timeouts": {"timeouts": None},
        "no_episode_end": {"timeouts": np.zeros(n, bool)},
        "empty": {k: np.zeros((0,) + s, d) for k, s, d in (("observations", (29,), np.float32),
                                                          ("actions", (8,), np.float32), ("rewards", (), np.float32),
                                                          ("terminals", (), bool), ("timeouts", (), bool),
                                                          ("infos/goal", (2,), np.float32))},
    }
    for name, override in shapes.items():
        files[name] = tmp_path / f"{name}.hdf5"
        _write_d4rl(files[name], **override)
    bad = {name: _fuzz_convert("d4rl_maze", tmp_path, ["--source.type=d4rl_maze", f"--source.path={p}"], str(p))
           for name, p in files.items()}
    others = {k: v for k, v in bad.items() if v not in ("clean", "converted")}
    assert not others, others
    # A file whose every array is wrong cannot have converted.
    for name in ("obs_1d", "obs_nan", "actions_short", "random_20000", "truncated_at_30"):
        if name in bad:
            assert bad[name] == "clean", (name, bad[name])


def _ego4d_fixture(root: Path) -> Path:
    clips = root / "v2" / "clips"
    clips.mkdir(parents=True)
    shutil.copy(VIDEOS / "real_robot/close_drawer.mp4", clips / "c1.mp4")
    meta = {"videos": [{"video_uid": "v1", "duration_sec": 2.0, "scenarios": ["Robot"]}],
            "clips": [{"clip_uid": "c1", "video_uid": "v1", "video_start_sec": 0.0, "video_end_sec": 2.0}]}
    (root / "v2" / "ego4d.json").write_text(json.dumps(meta))
    return root / "v2" / "ego4d.json"


@pytest.mark.skipif(not VIDEOS.is_dir(), reason=f"real test videos not found at {VIDEOS}")
def test_fuzz_ego4d_metadata_and_clips(tmp_path):
    rng = np.random.default_rng(2)
    root = tmp_path / "ego"
    meta_path = _ego4d_fixture(root)
    good_meta = meta_path.read_bytes()
    good_clip = (root / "v2" / "clips" / "c1.mp4").read_bytes()
    args = ["--source.type=ego4d", f"--source.root={root}", "--source.num_workers=1", "--source.fps=5"]
    results = {}
    structures = {
        "videos_not_a_list": {"videos": 3, "clips": []},
        "clip_not_a_dict": {"videos": [{"video_uid": "v1"}], "clips": ["c1"]},
        "start_not_a_number": {"videos": [{"video_uid": "v1"}],
                               "clips": [{"clip_uid": "c1", "video_uid": "v1", "video_start_sec": "abc",
                                          "video_end_sec": 2.0}]},
        "negative_time": {"videos": [{"video_uid": "v1"}],
                          "clips": [{"clip_uid": "c1", "video_uid": "v1", "video_start_sec": -5,
                                     "video_end_sec": 2.0}]},
        "no_clip_uid": {"videos": [{"video_uid": "v1"}], "clips": [{"video_uid": "v1"}]},
        "a_list": [1, 2, 3],
    }
    for name, data in [*_bad_bytes(good_meta, rng).items(), *((k, json.dumps(v).encode()) for k, v in structures.items())]:
        meta_path.write_bytes(data)
        results[f"meta_{name}"] = _fuzz_convert("ego4d", tmp_path, args, str(meta_path))
    meta_path.write_bytes(good_meta)
    clip = root / "v2" / "clips" / "c1.mp4"
    for name, data in _bad_bytes(good_clip, rng).items():
        clip.write_bytes(data)
        # Strict: the bad clip stops the conversion; not strict: it is skipped, and with nothing left
        # to write that is one line too (naming the clip).
        results[f"clip_{name}_strict"] = _fuzz_convert("ego4d", tmp_path, [*args, "--source.strict=true"], str(clip))
        results[f"clip_{name}"] = _fuzz_convert("ego4d", tmp_path, args, str(clip))
    others = {k: v for k, v in results.items() if v not in ("clean", "converted")}
    assert not others, others
    assert results["meta_start_not_a_number"] == "clean" and results["clip_random_20000"] == "clean"


def _faststart(src: Path, dst: Path) -> None:
    """Remux with the index at the front: a cut copy still opens and decodes its first part."""
    import av

    with av.open(str(src)) as i, av.open(str(dst), "w", options={"movflags": "faststart"}) as o:
        s = i.streams.video[0]
        out = o.add_stream_from_template(s)
        for p in i.demux(s):
            if p.dts is not None:
                p.stream = out
                o.mux(p)


@pytest.mark.skipif(not VIDEOS.is_dir(), reason=f"real test videos not found at {VIDEOS}")
def test_fuzz_video_folder_files_and_manifest(tmp_path):
    rng = np.random.default_rng(3)
    folder = tmp_path / "videos" / "task"
    folder.mkdir(parents=True)
    _faststart(VIDEOS / "real_robot/push_bottle.mp4", tmp_path / "fast.mp4")
    valid = (tmp_path / "fast.mp4").read_bytes()
    args = ["--source.type=video_folder", f"--source.root={tmp_path / 'videos'}", "--source.num_workers=1"]
    results = {}
    clip = folder / "clip.mp4"
    for name, data in [*_bad_bytes(valid, rng).items(), ("empty", b"")]:
        clip.write_bytes(data)
        results[name] = _fuzz_convert("video_folder", tmp_path, [*args, "--source.strict=true"], str(clip))
    clip.unlink()
    manifest = tmp_path / "videos" / "manifest.csv"
    shutil.copy(VIDEOS / "real_robot/push_bottle.mp4", folder / "ok.mp4")
    for name, data in [("binary", rng.integers(0, 256, 5000, dtype=np.uint8).tobytes()),
                       ("no_columns", b"a,b\n1,2\n"), ("missing_file", b"file,task\nnope.mp4,t\n"),
                       ("ragged", b"file,task\ntask/ok.mp4,t,extra,more\ntask/ok.mp4\n"), ("header_only", b"file,task\n")]:
        manifest.write_bytes(data)
        m_args = ["--source.type=video_folder", f"--source.manifest={manifest}", "--source.num_workers=1"]
        must = str(tmp_path / "videos" / "nope.mp4") if name == "missing_file" else str(manifest)
        results[f"manifest_{name}"] = _fuzz_convert("video_folder", tmp_path, m_args, must)
    others = {k: v for k, v in results.items() if v not in ("clean", "converted")}
    assert not others, others
    assert results["manifest_binary"] == "clean" and results["empty"] == "clean"


def test_fuzz_minari_data_file(tmp_path, monkeypatch):
    pytest.importorskip("minari", reason="the minari extra is not installed")
    sys.path.insert(0, str(Path(__file__).parent))
    from test_convert_minari import record_minari_pointmaze

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    record_minari_pointmaze()
    data_files = sorted((tmp_path / "minari").rglob("*.hdf5"))
    assert data_files, "minari wrote no hdf5 file"
    data = data_files[0]
    valid = data.read_bytes()
    rng = np.random.default_rng(4)
    args = ["--source.type=minari", "--source.dataset_id=test/pointmaze-medium-v0", "--source.robot=point",
            "--source.maze=medium"]
    results = {}
    for name, blob in _bad_bytes(valid, rng).items():
        data.write_bytes(blob)
        results[name] = _fuzz_convert("minari", tmp_path, args, "minari:test/pointmaze-medium-v0")
    others = {k: v for k, v in results.items() if v not in ("clean", "converted")}
    assert not others, others
    assert results["random_20000"] == "clean"


def test_fuzz_generated_source_options(tmp_path):
    results = {}
    for name, args in {"negative_episodes": ["--source.episodes=-3"], "zero_length": ["--source.episode_length=0"],
                       "unknown_maze": ["--source.maze=spiral"], "radius_negative": ["--source.corrupt=true",
                                                                                    "--source.corrupt_radius=-1"],
                       "goal_one_number": ["--source.corrupt=true", "--source.goal=[3]"]}.items():
        results[name] = _fuzz_convert("pointmaze", tmp_path, ["--source.type=pointmaze", *args], "")
    assert all(v == "clean" for v in results.values()), results


@pytest.fixture(scope="module", autouse=True)
def _report_fuzz_counts():
    yield
    if FUZZ_RESULTS:
        total = sum(len(v) for v in FUZZ_RESULTS.values())
        clean = sum(v.count("clean") for v in FUZZ_RESULTS.values())
        converted = sum(v.count("converted") for v in FUZZ_RESULTS.values())
        per = ", ".join(f"{k} {len(v)}" for k, v in FUZZ_RESULTS.items())
        print(f"\nfuzz: {total} inputs ({per}): {clean} one-line errors naming the input with nothing written, "
              f"{converted} still-complete files converted, {total - clean - converted} other outcomes")


# --------------------------------------------------------------------------- kills and reruns


def _wait_for(pred, timeout: float, what: str) -> None:
    t0 = time.time()
    while not pred():
        if time.time() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def _data_columns(root: Path) -> dict[str, np.ndarray]:
    import pyarrow.parquet as pq

    table = pq.read_table(sorted((root / "data").rglob("*.parquet")))
    return {c: np.asarray(table.column(c).to_pylist()) for c in table.column_names}


PM_ARGS = ["--source.type=pointmaze", "--source.episodes=16", "--source.episode_length=40", "--source.seed=5",
           "--repo_id=kill/pm", "--progress=false"]


@pytest.mark.parametrize("seed", [0, 1])
def test_killed_conversion_leaves_no_debris_and_the_rerun_equals_a_clean_run(tmp_path, seed):
    clean, killed = tmp_path / "clean" / "pm", tmp_path / "killed" / "pm"
    assert _run("convert", *PM_ARGS, f"--root={clean}").returncode == 0
    proc = subprocess.Popen([PY, "-m", "viva_lerobot.scripts.convert", *PM_ARGS, f"--root={killed}"],
                            env=_env(), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_for(lambda: _leftovers(killed.parent, "pm") or proc.poll() is not None, 120, "the conversion to start")
    time.sleep(random.Random(seed).uniform(0.0, 1.5))  # a random point of the writing
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not killed.exists() or proc.returncode == 0  # never a half dataset in place
    r = _run("convert", *PM_ARGS, f"--root={killed}", "--overwrite=true")
    assert r.returncode == 0, r.stderr[-2000:]
    assert not _leftovers(killed.parent, "pm"), "the rerun removed what the killed run left"
    a, b = _data_columns(clean), _data_columns(killed)
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_sigterm_cleans_up_like_ctrl_c(tmp_path):
    out = tmp_path / "pm"
    proc = subprocess.Popen([PY, "-m", "viva_lerobot.scripts.convert", *PM_ARGS, f"--root={out}"],
                            env=_env(), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: _leftovers(tmp_path, "pm") or proc.poll() is not None, 120, "the conversion to start")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err[-2000:]
    assert "terminated" in err
    assert not out.exists() and not _leftovers(tmp_path, "pm")


def test_stale_temporary_folders_of_dead_processes_are_removed(tmp_path):
    dead = subprocess.Popen([PY, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".pm.tmp-{dead.pid}"
    (stale / "meta").mkdir(parents=True)
    alive = tmp_path / f".pm.tmp-{os.getppid()}"  # a running process's: never touched
    alive.mkdir()
    r = _run("convert", "--source.type=pointmaze", "--source.episodes=2", "--source.episode_length=10",
             f"--root={tmp_path / 'pm'}", "--progress=false")
    assert r.returncode == 0, r.stderr[-2000:]
    assert not stale.exists() and alive.exists()
    assert "no longer running" in r.stderr


@pytest.mark.skipif(not VIDEOS.is_dir(), reason=f"real test videos not found at {VIDEOS}")
def test_failed_video_conversion_keeps_shards_only_when_a_rerun_can_use_them(tmp_path):
    folder = tmp_path / "videos" / "t"
    folder.mkdir(parents=True)
    (folder / "a_bad.mp4").write_bytes(b"\x00" * 5000)  # first in sorted order: nothing finished before it
    shutil.copy(VIDEOS / "real_robot/close_drawer.mp4", folder / "b_good.mp4")
    args = ["--source.type=video_folder", f"--source.root={tmp_path / 'videos'}", "--source.num_workers=1",
            "--source.shard_frames=1", "--source.strict=true", "--progress=false"]
    out = tmp_path / "out"
    r = _run("convert", *args, f"--root={out}")
    assert _is_clean_error(r, "viva-convert", str(folder / "a_bad.mp4")), r.stderr[-2000:]
    assert not _leftovers(tmp_path, "out"), "no finished shard: the work folder goes"
    # Now the bad clip sorts last: the good one's shard is finished first, and kept for the rerun.
    (folder / "a_bad.mp4").rename(folder / "z_bad.mp4")
    r = _run("convert", *args, f"--root={out}")
    assert r.returncode == 2 and "rerun the same command to reuse them" in r.stderr
    shards = tmp_path / ".out.shards"
    assert shards.is_dir() and not (shards / ".lock").exists()
    (folder / "z_bad.mp4").unlink()
    r = _run("convert", *args, f"--root={out}")
    assert r.returncode == 0 and "resuming: 1 of 1 shards" in r.stderr, r.stderr[-2000:]
    assert not _leftovers(tmp_path, "out")


# --------------------------------------------------------------------------- the overwrite rule


def test_overwrite_replaces_only_a_dataset_or_an_empty_folder(tmp_path):
    thesis = tmp_path / "mine"
    thesis.mkdir()
    (thesis / "thesis.txt").write_text("years of work")
    small = ["--source.type=pointmaze", "--source.episodes=2", "--source.episode_length=10", "--progress=false"]
    r = _run("convert", *small, f"--root={thesis}", "--overwrite=true")
    assert _is_clean_error(r, "viva-convert", "thesis.txt"), r.stderr[-2000:]
    assert (thesis / "thesis.txt").read_text() == "years of work"
    empty = tmp_path / "empty"
    empty.mkdir()
    assert _run("convert", *small, f"--root={empty}", "--overwrite=true").returncode == 0
    assert _run("convert", *small, f"--root={empty}", "--overwrite=true", "--source.seed=9").returncode == 0
    a_file = tmp_path / "file"
    a_file.write_text("x")
    assert _is_clean_error(_run("convert", *small, f"--root={a_file}", "--overwrite=true"), "viva-convert",
                           "not a folder")


# --------------------------------------------------------------------------- video truncation


@pytest.mark.skipif(not VIDEOS.is_dir(), reason=f"real test videos not found at {VIDEOS}")
def test_a_truncated_but_openable_video_is_a_bad_clip(tmp_path):
    import av

    from converters.video_common import sampled_frames
    from viva_lerobot.errors import SourceError

    fast = tmp_path / "fast.mp4"
    _faststart(VIDEOS / "real_robot/fold_towel.mp4", fast)
    cut = tmp_path / "videos" / "t" / "cut.mp4"
    cut.parent.mkdir(parents=True)
    cut.write_bytes(fast.read_bytes()[:60_000])
    with av.open(str(cut)) as c:  # it opens, announces 50 frames, and decodes fewer
        announced = c.streams.video[0].frames
        decoded = sum(1 for _ in c.decode(video=0))
    assert announced == 50 and decoded < 48
    with pytest.raises(SourceError, match=rf"truncated: decoded {decoded} of the 50 frames"):
        list(sampled_frames(cut, 25))
    args = ["--source.type=video_folder", f"--source.root={tmp_path / 'videos'}", "--source.num_workers=1",
            "--progress=false"]
    r = _run("convert", *args, "--source.strict=true", f"--root={tmp_path / 'o1'}")
    assert _is_clean_error(r, "viva-convert", str(cut)) and "truncated" in r.stderr
    shutil.copy(VIDEOS / "real_robot/fold_towel.mp4", cut.parent / "whole.mp4")
    r = _run("convert", *args, f"--root={tmp_path / 'o2'}")
    assert r.returncode == 0, r.stderr[-2000:]
    meta = json.loads((tmp_path / "o2" / "meta" / "viva.json").read_text())
    assert [s["file"] for s in meta["skipped"]] == [str(cut)] and "truncated" in meta["skipped"][0]["reason"]
    assert "truncated" in (tmp_path / "o2" / "README.md").read_text()


@pytest.mark.skipif(not VIDEOS.is_dir(), reason=f"real test videos not found at {VIDEOS}")
def test_small_input_errors_say_what_is_wrong(tmp_path):
    args = ["--source.type=video_folder", "--source.num_workers=1", "--progress=false", "--source.strict=true"]
    empty = tmp_path / "v" / "t" / "empty.mp4"
    empty.parent.mkdir(parents=True)
    empty.write_bytes(b"")
    r = _run("convert", *args, f"--source.root={tmp_path / 'v'}", f"--root={tmp_path / 'o'}")
    assert _is_clean_error(r, "viva-convert", str(empty)) and "empty file" in r.stderr
    a_file = tmp_path / "v" / "t" / "empty.mp4"
    r = _run("convert", *args, f"--source.root={a_file}", f"--root={tmp_path / 'o'}")
    assert _is_clean_error(r, "viva-convert", str(a_file)) and "is a file, not a folder" in r.stderr
    # A listed Ego4D clip that is not downloaded is in the log and in the card, not only in viva.json.
    root = tmp_path / "ego"
    meta_path = _ego4d_fixture(root)
    meta = json.loads(meta_path.read_text())
    meta["clips"].append({"clip_uid": "c-missing", "video_uid": "v1", "video_start_sec": 0, "video_end_sec": 1})
    meta_path.write_text(json.dumps(meta))
    r = _run("convert", "--source.type=ego4d", f"--source.root={root}", "--source.num_workers=1",
             "--progress=false", f"--root={tmp_path / 'e'}")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "not downloaded" in r.stderr and "c-missing" in r.stderr
    assert "1 listed clips not downloaded" in (tmp_path / "e" / "README.md").read_text()


# --------------------------------------------------------------------------- damaged datasets


def test_a_damaged_local_dataset_is_one_line_and_never_reaches_the_hub(tmp_path, pointmaze_small, monkeypatch):
    import huggingface_hub

    calls = []
    for name in ("snapshot_download", "hf_hub_download"):
        monkeypatch.setattr(huggingface_hub, name, lambda *a, _n=name, **k: calls.append(_n))
    import lerobot.datasets.lerobot_dataset as lds

    monkeypatch.setattr(lds, "snapshot_download", lambda *a, **k: calls.append("lerobot.snapshot_download"))

    from viva_lerobot.data.index import EpisodeIndex
    from viva_lerobot.data.local import DamagedDataset

    damaged = tmp_path / "pm"
    shutil.copytree(pointmaze_small, damaged)
    data_file = sorted((damaged / "data").rglob("*.parquet"))[0]
    data_file.unlink()
    with pytest.raises(DamagedDataset, match="missing: data/chunk-000/file-000.parquet"):
        EpisodeIndex([damaged], cache_dir=tmp_path / "cache")
    (damaged / "meta" / "tasks.parquet").unlink()
    with pytest.raises(DamagedDataset, match="missing meta/tasks.parquet"):
        EpisodeIndex([damaged], cache_dir=tmp_path / "cache")
    assert calls == []
    r = _run("train", f"--dataset.root={damaged}", f"--output_dir={tmp_path / 'run'}", "--tracker=none")
    assert _is_clean_error(r, "viva-train", str(damaged)), r.stderr[-2000:]


# --------------------------------------------------------------------------- training faults


TRAIN_ARGS = ["--steps=240", "--save_every=40", "--log_every=10", "--tracker=none", "--model.type=monolithic", "--model.hidden_dims=[64,64]",
              "--optimizer.batch_size=64", "--num_workers=0", "--torch_threads=1", "--mixed_precision=no"]


def _train_log(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]


def _final_weights(out: Path) -> dict:
    from safetensors.torch import load_file

    return load_file(out / "final" / "model.safetensors")


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory, pointmaze_small) -> Path:
    out = tmp_path_factory.mktemp("ref") / "run"
    r = _run("train", f"--dataset.root={pointmaze_small}", f"--output_dir={out}", *TRAIN_ARGS)
    assert r.returncode == 0, r.stderr[-2000:]
    return out


def _assert_same_run(a: Path, b: Path) -> None:
    la, lb = _train_log(a), _train_log(b)
    assert [r["step"] for r in la] == [r["step"] for r in lb]
    np.testing.assert_allclose([r["loss"] for r in la], [r["loss"] for r in lb], rtol=1e-5)
    wa, wb = _final_weights(a), _final_weights(b)
    for k in wa:
        np.testing.assert_allclose(wa[k].numpy(), wb[k].numpy(), rtol=1e-5, atol=1e-6, err_msg=k)


def test_training_killed_at_a_random_point_resumes_to_the_uninterrupted_run(tmp_path, pointmaze_small, reference_run):
    out = tmp_path / "run"
    proc = subprocess.Popen([PY, "-m", "viva_lerobot.scripts.train", f"--dataset.root={pointmaze_small}",
                             f"--output_dir={out}", *TRAIN_ARGS], env=_env(), cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_for(lambda: (out / "checkpoints" / "last").exists() or proc.poll() is not None, 180, "a checkpoint")
    time.sleep(random.Random(7).uniform(0.0, 1.0))
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    r = _run("train", f"--dataset.root={pointmaze_small}", f"--output_dir={out}", *TRAIN_ARGS, "--resume=true")
    assert r.returncode == 0, r.stderr[-2000:]
    _assert_same_run(out, reference_run)


def test_resume_skips_a_damaged_last_checkpoint_and_says_so(tmp_path, pointmaze_small, reference_run):
    out = tmp_path / "run"
    shutil.copytree(reference_run, out, symlinks=True)
    shutil.rmtree(out / "final")
    (out / "metrics.json").unlink()
    shutil.rmtree(out / "checkpoints" / "000000240")  # back to the state of a run killed after step 200
    newest = out / "checkpoints" / "000000200"
    weights = newest / "model.safetensors"
    blob = bytearray(weights.read_bytes())
    blob[len(blob) // 2] ^= 0xFF  # one flipped byte: the file still parses, the checksum does not match
    weights.write_bytes(bytes(blob))
    r = _run("train", f"--dataset.root={pointmaze_small}", f"--output_dir={out}", *TRAIN_ARGS, "--resume=true")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "000000200 is damaged" in r.stderr and "sha256" in r.stderr
    assert "resuming from" in r.stderr and "000000160" in r.stderr
    _assert_same_run(out, reference_run)


def test_damaged_weights_are_one_line_naming_the_file(tmp_path, pointmaze_small, reference_run):
    bad = tmp_path / "value"
    shutil.copytree(reference_run / "final", bad)
    (bad / "model.safetensors").write_bytes((bad / "model.safetensors").read_bytes()[:300])
    weights = str(bad / "model.safetensors")
    r = _run("eval_value", f"--model_dir={bad}", f"--dataset.root={pointmaze_small}", f"--output_dir={tmp_path / 'e'}")
    assert _is_clean_error(r, "viva-eval-value", weights), r.stderr[-2000:]
    r = _run("train", f"--dataset.root={pointmaze_small}", f"--output_dir={tmp_path / 'ft'}", f"--init_from={bad}",
             "--steps=2", "--tracker=none")
    assert _is_clean_error(r, "viva-train", weights), r.stderr[-2000:]
    (bad / "config.json").write_text("{not json")
    r = _run("eval_value", f"--model_dir={bad}", f"--dataset.root={pointmaze_small}", f"--output_dir={tmp_path / 'e'}")
    assert _is_clean_error(r, "viva-eval-value", str(bad / "config.json")), r.stderr[-2000:]
    # Every checkpoint damaged: resume says so, naming the newest.
    run = tmp_path / "run"
    shutil.copytree(reference_run, run, symlinks=True)
    for ck in (run / "checkpoints").iterdir():
        if ck.name.isdigit():
            (ck / "model.safetensors").write_bytes(b"junk")
    r = _run("train", f"--dataset.root={pointmaze_small}", f"--output_dir={run}", *TRAIN_ARGS, "--resume=true",
             "--steps=400")
    assert _is_clean_error(r, "viva-train", "every checkpoint"), r.stderr[-2000:]


def test_resume_of_a_finished_run_changes_nothing_and_fewer_steps_is_an_error(tmp_path, pointmaze_small,
                                                                          reference_run):
    out = tmp_path / "run"
    shutil.copytree(reference_run, out, symlinks=True)
    before = (out / "metrics.json").read_text()
    r = _run("train", f"--dataset.root={pointmaze_small}", f"--output_dir={out}", *TRAIN_ARGS, "--resume=true")
    assert r.returncode == 0 and "already finished at step 240" in r.stderr, r.stderr[-2000:]
    assert (out / "metrics.json").read_text() == before
    r = _run("train", f"--dataset.root={pointmaze_small}", f"--output_dir={out}", *TRAIN_ARGS, "--resume=true",
             "--steps=100")
    assert _is_clean_error(r, "viva-train", "past --steps=100"), r.stderr[-2000:]


def test_non_finite_stop_names_only_a_healthy_checkpoint(tmp_path):
    sys.path.insert(0, str(Path(__file__).parent))
    from test_icvf_trainer import chain_config, chain_index

    from viva_lerobot.icvf.config import OptimizerConfig
    from viva_lerobot.icvf.trainer import NonFiniteLossError, train

    out = tmp_path / "diverged"
    # lr 1e30: step 1's update already sends the weights to ~1e30, step 2's loss is inf.
    cfg = chain_config(out, steps=50, save_every=1, log_every=1, optimizer=OptimizerConfig(lr=1e30, batch_size=64))
    with pytest.raises(NonFiniteLossError, match=r"no healthy checkpoint was written .*000000001 is not: its weights "
                                                 r"reach") as err:
        train(cfg, chain_index())
    assert err.value.healthy is None
    # A healthy run that diverges later names its last healthy checkpoint.
    out = tmp_path / "late"
    from viva_lerobot.icvf import trainer as T

    real_update = T.update_step
    calls = [0]

    def update_then_explode(accelerator, model, target, optimizer, batch, cfg):
        calls[0] += 1
        if calls[0] == 21:  # the weights blow up at step 21, the loss turns non-finite at step 22
            import torch

            with torch.no_grad():
                for p in accelerator.unwrap_model(model).parameters():
                    p.mul_(1e30)
        return real_update(accelerator, model, target, optimizer, batch, cfg)

    T.update_step = update_then_explode
    try:
        with pytest.raises(NonFiniteLossError) as err:
            train(chain_config(out, steps=60, save_every=10, log_every=5), chain_index())
    finally:
        T.update_step = real_update
    assert err.value.healthy is not None and err.value.healthy.name == "000000020", str(err.value)


# --------------------------------------------------------------------------- multi-process launches


def test_a_launch_that_accelerate_does_not_see_is_refused(monkeypatch):
    from types import SimpleNamespace

    import torch

    from viva_lerobot.distributed import check_launch, threads_per_process

    one = SimpleNamespace(num_processes=1, process_index=0, device=torch.device("cpu"))
    monkeypatch.setenv("WORLD_SIZE", "2")
    with pytest.raises(VivaError, match="ACCELERATE_USE_CPU=true accelerate launch --multi_gpu --num_processes=2"):
        check_launch(one)
    check_launch(SimpleNamespace(num_processes=2, process_index=1, device=torch.device("cpu")))
    monkeypatch.delenv("WORLD_SIZE")
    monkeypatch.setenv("ACCELERATE_MIXED_PRECISION", "no")
    monkeypatch.setenv("MASTER_PORT", "29500")
    with pytest.raises(VivaError, match="simple launcher started only this one"):
        check_launch(one)
    monkeypatch.delenv("MASTER_PORT")
    check_launch(one)
    monkeypatch.setenv("LOCAL_WORLD_SIZE", "2")
    two = SimpleNamespace(num_processes=2, process_index=0, device=torch.device("cpu"))
    assert threads_per_process(two, None) == max(1, len(os.sched_getaffinity(0)) // 2)
    assert threads_per_process(two, 3) == 3


def _accelerate(*args: str, env: dict) -> subprocess.CompletedProcess:
    exe = Path(PY).parent / "accelerate"
    return subprocess.run([str(exe), "launch", *args], capture_output=True, text=True, timeout=900, env=env, cwd=ROOT)


def test_a_wrong_cpu_launch_stops_with_how_to_launch(tmp_path, pointmaze_small):
    r = _accelerate("--multi_gpu", "--num_processes=2", "-m", "viva_lerobot.scripts.train",
                    f"--dataset.root={pointmaze_small}", f"--output_dir={tmp_path / 'r'}", "--steps=5",
                    "--tracker=none", env=_env())
    assert r.returncode != 0
    assert "ACCELERATE_USE_CPU=true accelerate launch --multi_gpu --num_processes=2" in r.stderr
    assert not (tmp_path / "r" / "checkpoints").exists()


@pytest.mark.slow
def test_two_process_gloo_training_on_cpu_matches_one_process(tmp_path, pointmaze_small):
    args = [f"--dataset.root={pointmaze_small}", "--steps=400", "--log_every=50", "--save_every=200",
            "--tracker=none", "--model.type=monolithic", "--model.hidden_dims=[128,128]", "--optimizer.batch_size=128", "--num_workers=0",
            "--mixed_precision=no"]
    r = _accelerate("--multi_gpu", "--num_processes=2", "-m", "viva_lerobot.scripts.train", *args,
                    f"--output_dir={tmp_path / 'two'}", env=_env(ACCELERATE_USE_CPU="true"))
    assert r.returncode == 0, r.stderr[-3000:]
    single = _cli("train", *args, f"--output_dir={tmp_path / 'one'}", "--torch_threads=1")
    assert single.returncode == 0, single.stderr[-3000:]
    two, one = _train_log(tmp_path / "two"), _train_log(tmp_path / "one")
    assert [r["step"] for r in two] == list(range(50, 401, 50))  # one log line per step, not one per process
    first, last_two, last_one = one[0]["loss_avg"], two[-1]["loss_avg"], one[-1]["loss_avg"]
    assert last_two < 0.5 * first and last_one < 0.5 * first
    assert abs(last_two - last_one) < 0.35 * last_one, (last_two, last_one)
