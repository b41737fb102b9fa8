"""Faults and bad input: what docs/reliability.md promises, kept true.

- The precision choice follows the hardware (`auto`), and `no` / `false` mean float32.
- A bad setting of any command is one line and exit 2.
- Fuzzed inputs for every source type that reads files (random bytes, truncations at several
  offsets, wrong shapes and types): each is either converted (the file was still complete) or one
  clean line naming the file, exit 2, with nothing written; never anything else. The same for
  generator options (pointmaze, roboverse), goal files, the reward model's folders and damaged
  files in viva-train / viva-rl output folders on --resume (resumed, or one line naming the file).
- Wrong JSON kinds, damaged logs, over-long, unwritable or glob-holding output paths, number lists
  in the form --help shows, a saved value's checksum, and maze envs' temporary XML files.
- Kills (SIGKILL at a random point, SIGTERM) of conversions and of training, then a rerun: the
  result equals an uninterrupted run, and no debris is left.
- Damaged checkpoints, weights and datasets: one line naming the file; resume falls back to the
  last intact checkpoint; a damaged local dataset never reaches the hub.
- `--overwrite=true` replaces only a dataset or an empty folder.

Counts of the fuzz cases are printed (`pytest tests/test_faults.py -s`) and quoted in docs/reliability.md.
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
NEWER_REFUSALS: list[str] = []  # the newer commands' bad inputs (the last section), counted in docs/reliability.md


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
    """Exit 2, exactly one `<command>: error:` line that names `must_name`, the last line (an error that
    runs on over several lines is not one line), and no traceback."""
    errors = _error_lines(r.stderr, command)
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    return (r.returncode == 2 and len(errors) == 1 and "Traceback" not in r.stderr and lines[-1] == errors[0]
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

    monkeypatch.delenv(P.AUTO_ENV, raising=False)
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


def test_auto_on_this_machine_follows_proc_cpuinfo(monkeypatch):
    monkeypatch.delenv(P.AUTO_ENV, raising=False)
    flags = set()
    text = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    for line in text.splitlines():
        if line.startswith("flags"):
            flags = set(line.split(":", 1)[1].split())
            break
    has_bf16 = bool(flags & {"amx_bf16", "avx512_bf16"})
    assert P.resolve("auto", "cpu").is_bf16 == has_bf16


@pytest.mark.parametrize("forced,expect", [("bf16", "bf16"), ("no", "no"), ("float32", "no"), ("", None)])
def test_an_environment_variable_forces_what_auto_picks_on_any_cpu(monkeypatch, forced, expect):
    monkeypatch.setenv(P.AUTO_ENV, forced)
    unforced = P.cpu_has_fast_bf16()[0]
    chosen = P.resolve("auto", "cpu")
    assert chosen.name == (expect or ("bf16" if unforced else "no"))
    if expect:
        assert P.AUTO_ENV in chosen.reason and chosen.reason.startswith("auto: forced")
    assert P.resolve("no", "cpu").name == "no" and P.resolve("bf16", "cpu").name == "bf16"  # explicit wins
    monkeypatch.setenv(P.AUTO_ENV, "fp16")
    with pytest.raises(VivaError, match=f"{P.AUTO_ENV}='fp16'.*bf16 or no"):
        P.resolve("auto", "cpu")


def test_no_recipe_forces_bf16():
    import yaml

    for recipe in sorted((ROOT / "recipes").glob("*.yaml")):
        cfg = yaml.safe_load(recipe.read_text()) or {}
        assert cfg.get("mixed_precision", "auto") == "auto", recipe.name
        assert (cfg.get("agent") or {}).get("precision", "auto") == "auto", recipe.name


def test_train_accepts_no_and_false_and_logs_the_choice(tmp_path, pointmaze_small):
    for value in ("no", "false"):
        out = tmp_path / value
        r = _run("train", f"--dataset.root={pointmaze_small}", f"--output_dir={out}", "--steps=3", "--log_freq=3",
                 "--tracker=none", f"--mixed_precision={value}", "--model.type=monolithic", "--model.hidden_dims=[32,32]")
        assert r.returncode == 0, r.stderr[-2000:]
        assert "viva-train precision: float32 (asked for)" in r.stderr
        assert json.loads((out / "metrics.json").read_text())["precision"] == "float32"
    r = _run("train", f"--dataset.root={pointmaze_small}", f"--output_dir={tmp_path / 'auto'}", "--steps=3",
             "--log_freq=3", "--tracker=none", "--model.type=monolithic", "--model.hidden_dims=[32,32]")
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
    r = _run("convert", *source_args, f"--dataset.root={out}", "--dataset.repo_id=fuzz/out", "--progress=false")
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
              f"{converted} still-usable inputs converted, loaded or resumed, {total - clean - converted} other outcomes")
    if NEWER_REFUSALS:
        per = {}
        for case in NEWER_REFUSALS:
            per[case.split(":")[0]] = per.get(case.split(":")[0], 0) + 1
        print(f"\nthe newer commands: {len(NEWER_REFUSALS)} bad inputs, each one line and exit 2 before any work ("
              + ", ".join(f"{k} {n}" for k, n in per.items()) + ")")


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
           "--dataset.repo_id=kill/pm", "--progress=false"]


@pytest.mark.parametrize("seed", [0, 1])
def test_killed_conversion_leaves_no_debris_and_the_rerun_equals_a_clean_run(tmp_path, seed):
    clean, killed = tmp_path / "clean" / "pm", tmp_path / "killed" / "pm"
    assert _run("convert", *PM_ARGS, f"--dataset.root={clean}").returncode == 0
    proc = subprocess.Popen([PY, "-m", "viva_lerobot.scripts.convert", *PM_ARGS, f"--dataset.root={killed}"],
                            env=_env(), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_for(lambda: _leftovers(killed.parent, "pm") or proc.poll() is not None, 120, "the conversion to start")
    time.sleep(random.Random(seed).uniform(0.0, 1.5))  # a random point of the writing
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    # Never a half dataset in place: the dataset is finished (lerobot's finalize, meta/viva.json, the card) in its
    # temporary folder and moved into place in one rename, so a kill that lands after that rename (a fast CPU, or
    # a late point of the draw) leaves the complete dataset, equal to the clean run's.
    if killed.exists():
        _assert_same_data(clean, killed)
        assert (killed / "meta" / "viva.json").is_file() and (killed / "README.md").is_file()
    r = _run("convert", *PM_ARGS, f"--dataset.root={killed}", "--overwrite=true")
    assert r.returncode == 0, r.stderr[-2000:]
    assert not _leftovers(killed.parent, "pm"), "the rerun removed what the killed run left"
    _assert_same_data(clean, killed)


def _assert_same_data(a_root: Path, b_root: Path) -> None:
    a, b = _data_columns(a_root), _data_columns(b_root)
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_sigterm_cleans_up_like_ctrl_c(tmp_path):
    out = tmp_path / "pm"
    proc = subprocess.Popen([PY, "-m", "viva_lerobot.scripts.convert", *PM_ARGS, f"--dataset.root={out}"],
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
             f"--dataset.root={tmp_path / 'pm'}", "--progress=false")
    assert r.returncode == 0, r.stderr[-2000:]
    assert not stale.exists() and alive.exists()
    assert "no longer running" in r.stderr


def test_a_replacement_killed_between_its_two_renames_gives_the_old_dataset_back(tmp_path):
    """--overwrite=true moves the old dataset aside, then the new one into place; a SIGKILL between the two left
    no dataset at the root and the old one where the next run's clean-up deleted it. Now the next command puts
    it back first, and then does what it was asked."""
    small = ["--source.type=pointmaze", "--source.episodes=2", "--source.episode_length=10", "--progress=false"]
    root = tmp_path / "pm"
    assert _run("convert", *small, f"--dataset.root={root}", "--source.seed=1").returncode == 0
    before = _data_columns(root)
    dead = subprocess.Popen([PY, "-c", "pass"])
    dead.wait()
    os.replace(root, tmp_path / f".pm.old-{dead.pid}")  # the state between the two renames
    (tmp_path / f".pm.tmp-{dead.pid}" / "meta").mkdir(parents=True)  # the new one, never moved in
    r = _run("convert", *small, f"--dataset.root={root}", "--source.seed=2")
    assert r.returncode == 2 and "already exists" in r.stderr, r.stderr[-2000:]  # the old one is back in place
    assert "restored the dataset" in r.stderr
    after = _data_columns(root)
    assert after.keys() == before.keys() and all(np.array_equal(before[k], after[k]) for k in before)
    assert _run("convert", *small, f"--dataset.root={root}", "--source.seed=2", "--overwrite=true").returncode == 0
    assert not _leftovers(tmp_path, "pm")


@pytest.mark.skipif(not VIDEOS.is_dir(), reason=f"real test videos not found at {VIDEOS}")
def test_failed_video_conversion_keeps_shards_only_when_a_rerun_can_use_them(tmp_path):
    folder = tmp_path / "videos" / "t"
    folder.mkdir(parents=True)
    (folder / "a_bad.mp4").write_bytes(b"\x00" * 5000)  # first in sorted order: nothing finished before it
    shutil.copy(VIDEOS / "real_robot/close_drawer.mp4", folder / "b_good.mp4")
    args = ["--source.type=video_folder", f"--source.root={tmp_path / 'videos'}", "--source.num_workers=1",
            "--source.shard_frames=1", "--source.strict=true", "--progress=false"]
    out = tmp_path / "out"
    r = _run("convert", *args, f"--dataset.root={out}")
    assert _is_clean_error(r, "viva-convert", str(folder / "a_bad.mp4")), r.stderr[-2000:]
    assert not _leftovers(tmp_path, "out"), "no finished shard: the work folder goes"
    # Now the bad clip sorts last: the good one's shard is finished first, and kept for the rerun.
    (folder / "a_bad.mp4").rename(folder / "z_bad.mp4")
    r = _run("convert", *args, f"--dataset.root={out}")
    assert r.returncode == 2 and "rerun the same command to reuse them" in r.stderr
    shards = tmp_path / ".out.shards"
    assert shards.is_dir() and not (shards / ".lock").exists()
    (folder / "z_bad.mp4").unlink()
    r = _run("convert", *args, f"--dataset.root={out}")
    assert r.returncode == 0 and "resuming: 1 of 1 shards" in r.stderr, r.stderr[-2000:]
    assert not _leftovers(tmp_path, "out")


# --------------------------------------------------------------------------- the overwrite rule


def test_overwrite_replaces_only_a_dataset_or_an_empty_folder(tmp_path):
    thesis = tmp_path / "mine"
    thesis.mkdir()
    (thesis / "thesis.txt").write_text("years of work")
    small = ["--source.type=pointmaze", "--source.episodes=2", "--source.episode_length=10", "--progress=false"]
    r = _run("convert", *small, f"--dataset.root={thesis}", "--overwrite=true")
    assert _is_clean_error(r, "viva-convert", "thesis.txt"), r.stderr[-2000:]
    assert (thesis / "thesis.txt").read_text() == "years of work"
    empty = tmp_path / "empty"
    empty.mkdir()
    assert _run("convert", *small, f"--dataset.root={empty}", "--overwrite=true").returncode == 0
    assert _run("convert", *small, f"--dataset.root={empty}", "--overwrite=true", "--source.seed=9").returncode == 0
    a_file = tmp_path / "file"
    a_file.write_text("x")
    assert _is_clean_error(_run("convert", *small, f"--dataset.root={a_file}", "--overwrite=true"), "viva-convert",
                           "not a folder")


def _tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_overwrite_deletes_nothing_but_a_datasets_own_files(tmp_path):
    """A meta/info.json does not make a folder a dataset to delete: a junk info.json beside
    someone's thesis, a real dataset with the user's notes in it or in its meta/, a folder with only
    a junk info.json: each is refused, one line naming what is in the way, and left byte for byte."""
    small = ["--source.type=pointmaze", "--source.episodes=2", "--source.episode_length=10", "--progress=false"]
    junk = tmp_path / "junk"
    (junk / "meta").mkdir(parents=True)
    (junk / "meta" / "info.json").write_text('{"mine": 1}')
    (junk / "thesis.txt").write_text("years of work")
    dataset = tmp_path / "dataset"
    assert _run("convert", *small, f"--dataset.root={dataset}").returncode == 0
    notes_top, notes_meta, only_info = tmp_path / "notes_top", tmp_path / "notes_meta", tmp_path / "only_info"
    shutil.copytree(dataset, notes_top)
    (notes_top / "my_notes.txt").write_text("do not lose")
    shutil.copytree(dataset, notes_meta)
    (notes_meta / "meta" / "my_notes.txt").write_text("do not lose")
    (only_info / "meta").mkdir(parents=True)
    (only_info / "meta" / "info.json").write_text("not json")
    for folder, needle in ((junk, "thesis.txt"), (notes_top, "my_notes.txt"), (notes_meta, "meta/my_notes.txt"),
                           (only_info, "meta/info.json")):
        before = _tree(folder)
        r = _run("convert", *small, f"--dataset.root={folder}", "--overwrite=true", "--source.seed=7")
        assert _is_clean_error(r, "viva-convert", needle), (folder.name, r.stderr[-2000:])
        assert _tree(folder) == before, folder.name
        assert not _leftovers(tmp_path, folder.name)
    # A dataset and nothing else is still replaced.
    r = _run("convert", *small, f"--dataset.root={dataset}", "--overwrite=true", "--source.seed=7")
    assert r.returncode == 0, r.stderr[-2000:]


def test_train_refuses_to_replace_a_finished_value_without_overwrite(tmp_path, pointmaze_small):
    """viva-train into an output_dir holding final/ or metrics.json but no checkpoints:
    one line, nothing touched; --overwrite=true replaces them."""
    out = tmp_path / "run"
    (out / "final").mkdir(parents=True)
    (out / "final" / "model.safetensors").write_bytes(b"a value someone trained for a week")
    (out / "metrics.json").write_text('{"spearman": 0.9}')
    before = _tree(out)
    args = [f"--dataset.root={pointmaze_small}", f"--output_dir={out}", *TRAIN_ARGS, "--steps=4", "--save_freq=4"]
    r = _run("train", *args)
    assert _is_clean_error(r, "viva-train", str(out)) and "--overwrite=true" in r.stderr, r.stderr[-2000:]
    assert _tree(out) == before
    (out / "final" / "model.safetensors").unlink()
    (out / "final").rmdir()
    r = _run("train", *args)  # metrics.json alone is a finished run too
    assert _is_clean_error(r, "viva-train", "metrics.json"), r.stderr[-2000:]
    r = _run("train", *args, "--overwrite=true")
    assert r.returncode == 0, r.stderr[-2000:]
    assert (out / "final" / "config.json").is_file() and json.loads((out / "metrics.json").read_text()) != {
        "spearman": 0.9}


# --------------------------------------------------------------------------- video truncation


@pytest.mark.skipif(not VIDEOS.is_dir(), reason=f"real test videos not found at {VIDEOS}")
def test_a_truncated_but_openable_video_is_a_bad_clip(tmp_path):
    import av

    from viva_lerobot.converters.video_common import sampled_frames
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
    r = _run("convert", *args, "--source.strict=true", f"--dataset.root={tmp_path / 'o1'}")
    assert _is_clean_error(r, "viva-convert", str(cut)) and "truncated" in r.stderr
    shutil.copy(VIDEOS / "real_robot/fold_towel.mp4", cut.parent / "whole.mp4")
    r = _run("convert", *args, f"--dataset.root={tmp_path / 'o2'}")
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
    r = _run("convert", *args, f"--source.root={tmp_path / 'v'}", f"--dataset.root={tmp_path / 'o'}")
    assert _is_clean_error(r, "viva-convert", str(empty)) and "empty file" in r.stderr
    a_file = tmp_path / "v" / "t" / "empty.mp4"
    r = _run("convert", *args, f"--source.root={a_file}", f"--dataset.root={tmp_path / 'o'}")
    assert _is_clean_error(r, "viva-convert", str(a_file)) and "is a file, not a folder" in r.stderr
    # A listed Ego4D clip that is not downloaded is in the log and in the card, not only in viva.json.
    root = tmp_path / "ego"
    meta_path = _ego4d_fixture(root)
    meta = json.loads(meta_path.read_text())
    meta["clips"].append({"clip_uid": "c-missing", "video_uid": "v1", "video_start_sec": 0, "video_end_sec": 1})
    meta_path.write_text(json.dumps(meta))
    r = _run("convert", "--source.type=ego4d", f"--source.root={root}", "--source.num_workers=1",
             "--progress=false", f"--dataset.root={tmp_path / 'e'}")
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


TRAIN_ARGS = ["--steps=240", "--save_freq=40", "--log_freq=10", "--tracker=none", "--model.type=monolithic", "--model.hidden_dims=[64,64]",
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
    r = _run("eval_value", f"--value.path={bad}", f"--dataset.root={pointmaze_small}", f"--output_dir={tmp_path / 'e'}")
    assert _is_clean_error(r, "viva-eval-value", weights), r.stderr[-2000:]
    r = _run("train", f"--dataset.root={pointmaze_small}", f"--output_dir={tmp_path / 'ft'}", f"--value.path={bad}",
             "--steps=2", "--tracker=none")
    assert _is_clean_error(r, "viva-train", weights), r.stderr[-2000:]
    (bad / "config.json").write_text("{not json")
    r = _run("eval_value", f"--value.path={bad}", f"--dataset.root={pointmaze_small}", f"--output_dir={tmp_path / 'e'}")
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
    cfg = chain_config(out, steps=50, save_freq=1, log_freq=1, optimizer=OptimizerConfig(lr=1e30, batch_size=64))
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
            train(chain_config(out, steps=60, save_freq=10, log_freq=5), chain_index())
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
    args = [f"--dataset.root={pointmaze_small}", "--steps=400", "--log_freq=50", "--save_freq=200",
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


# --------------------------------------------------------------------------- the restricted unpickler
# COG and Franka-kitchen files are pickles inside .npy files. viva_lerobot.data.safe_npy reads them
# without numpy's own constructors; these tests check that real files read exactly as np.load reads
# them, and fuzz the reader in child processes, so that a segfault is counted instead of ending pytest.


def _cog_trajectories(n: int = 2, T: int = 3, seed: int = 0) -> list[dict]:
    """Trajectories in COG's layout (what scripted_collect.py saves), with the numpy types it holds."""
    rng = np.random.default_rng(seed)

    def obs():
        return {"image": rng.integers(0, 256, (48, 48, 3), dtype=np.uint8), "state": rng.normal(size=10),
                "object_position": rng.normal(size=3).astype(np.float32)}

    trajs = []
    for _ in range(n):
        o = [obs() for _ in range(T + 1)]
        trajs.append({
            "observations": o[:-1], "next_observations": o[1:],
            "actions": [rng.uniform(-1, 1, 8).astype(np.float32) for _ in range(T)],
            "rewards": [np.float64(t == T - 1) for t in range(T)], "terminals": [np.bool_(False)] * T,
            "agent_infos": [{"done": False, "noise": np.float32(0.1)} for _ in range(T)],
            "env_infos": [{"grasp_success_target": np.bool_(t == T - 1), "num_objs": np.int64(1),
                           "target": np.str_("tray"), "height": np.float32(0.25)} for t in range(T)],
        })
    return trajs


def _kitchen_dict(n: int = 6, seed: int = 0) -> dict:
    """The method's Franka-kitchen file: one dict of arrays."""
    rng = np.random.default_rng(seed)
    dones = np.zeros(n, np.float32)
    dones[n // 2 - 1::n // 2] = 1
    return {"observations": {"image": rng.integers(0, 256, (n, 32, 32, 3), dtype=np.uint8),
                             "state": rng.normal(size=(n, 59)).astype(np.float32)},
            "actions": rng.uniform(-1, 1, (n, 9)).astype(np.float32), "rewards": np.zeros(n, np.float32),
            "dones_float": dones, "timeouts": np.zeros(n, bool)}


def _npy_bytes(obj, protocol: int | None = None) -> bytes:
    """np.save's file of `obj` (protocol None: np.save itself; else the same header and this protocol)."""
    import io

    from numpy.lib import format as npy_format

    buf = io.BytesIO()
    if protocol is None:
        np.save(buf, np.asarray(obj, dtype=object) if isinstance(obj, list) else obj, allow_pickle=True)
        return buf.getvalue()
    arr = np.empty(len(obj), dtype=object) if isinstance(obj, list) else np.empty((), dtype=object)
    if isinstance(obj, list):
        for i, v in enumerate(obj):
            arr[i] = v
    else:
        arr[()] = obj
    npy_format.write_array_header_1_0(buf, npy_format.header_data_from_array_1_0(arr))
    import pickle

    pickle.dump(arr, buf, protocol=protocol)
    return buf.getvalue()


def _payload_start(npy: bytes) -> int:
    """Offset of the pickle in a version 1.0 .npy file: after the magic, version, length and header."""
    return 10 + int.from_bytes(npy[8:10], "little")


def _other_numpy_names(raw: bytes) -> bytes:
    """The same pickle naming numpy 1.x's modules (numpy.core.*) if it names numpy 2.x's, or the reverse."""
    import pickletools

    start = _payload_start(raw)
    # Protocol 4 frames hold their length: drop them (they are optional) before names change length.
    frames = [pos for op, _, pos in pickletools.genops(raw[start:]) if op.name == "FRAME"]
    for pos in reversed(frames):
        raw = raw[:start + pos] + raw[start + pos + 9:]
    new, old = b"numpy._core.", b"numpy.core."
    src, dst = (new, old) if new in raw else (old, new)
    out = bytearray()
    i = 0
    while (j := raw.find(src, i)) >= 0:
        # protocols 4-5 write the module as SHORT_BINUNICODE (\x8c, one length byte) before it;
        # protocols 0-3 as a text GLOBAL line (no length)
        if j >= 2 and raw[j - 2] == 0x8C:
            out += raw[i:j - 1] + bytes([raw[j - 1] + len(dst) - len(src)])
        else:
            out += raw[i:j]
        out += dst
        i = j + len(src)
    return bytes(out + raw[i:])


def _assert_same(a, b, where="root"):
    """Equal values and the same types, dtypes, shapes and memory layouts, all the way down."""
    assert type(a) is type(b), (where, type(a), type(b))
    if isinstance(a, np.ndarray):
        assert (a.dtype, a.shape) == (b.dtype, b.shape), (where, a.dtype, a.shape, b.dtype, b.shape)
        assert (a.flags.c_contiguous, a.flags.f_contiguous) == (b.flags.c_contiguous, b.flags.f_contiguous), where
        if a.dtype == object:
            for i, (x, y) in enumerate(zip(a.flat, b.flat)):
                _assert_same(x, y, f"{where}[{i}]")
        else:
            np.testing.assert_array_equal(a, b, err_msg=where)
    elif isinstance(a, dict):
        assert list(a) == list(b), (where, list(a), list(b))
        for k in a:
            _assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{where}[{i}]")
    else:
        assert a == b or (a != a and b != b), (where, a, b)
        if isinstance(a, np.generic):
            assert a.dtype == b.dtype, where


@pytest.mark.parametrize("protocol", [None, 0, 1, 2, 3, 4, 5])
@pytest.mark.parametrize("names", ["as_written", "other_numpy"])
def test_safe_npy_reads_cog_and_kitchen_files_as_np_load_does(tmp_path, protocol, names):
    """A COG trajectory list and a kitchen dict, through every pickle protocol and both numpy
    module namings (1.x numpy.core, 2.x numpy._core): load_npy gives what np.load(allow_pickle=True)
    gives on these trusted files, with the same types, dtypes, shapes and layouts."""
    import warnings

    from viva_lerobot.data.safe_npy import load_npy

    extra = {"fortran": np.asfortranarray(np.arange(12.0).reshape(3, 4)), "big_endian": np.arange(4, dtype=">i4"),
             "strided": np.arange(24.0).reshape(2, 3, 4).transpose(1, 0, 2), "empty": np.zeros((0, 3), np.float32),
             "zero_d": np.array(7, np.int16), "text": np.array(["ab", "c"]), "raw": np.array([b"xy"]),
             "complex": np.array([1 + 2j], np.complex64), "tuple": (np.zeros(2), "x", 3), "bytes": b"\x00\x01",
             "nested": [np.ones((2, 2), bool), {"deep": np.float16(1.5)}], "none": None}
    trajs = _cog_trajectories()
    trajs[1]["env_infos"][0]["extra"] = extra
    for name, obj in (("pickplace_prior.npy", trajs), ("hinge_failures.npy", _kitchen_dict())):
        raw = _npy_bytes(obj, protocol)
        if names == "other_numpy":
            raw = _other_numpy_names(raw)
        p = tmp_path / name
        p.write_bytes(raw)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # numpy 2 reading numpy.core names
            expected = np.load(p, allow_pickle=True)
        _assert_same(expected, load_npy(p))


def _pickle_of(reduce_value, protocol: int = 2) -> bytes:
    """The pickle of an object whose __reduce__ is `reduce_value`: a crafted stream naming numpy's
    real functions (the pickler writes their names, nothing is called)."""
    import pickle

    class Crafted:
        def __reduce__(self):
            return reduce_value

    return pickle.dumps(Crafted(), protocol=protocol)


def _in_npy(payload: bytes, shape=(1,), descr="|O") -> bytes:
    import io

    from numpy.lib import format as npy_format

    buf = io.BytesIO()
    npy_format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False, "shape": shape})
    return buf.getvalue() + payload


def _issue_reproducer() -> bytes:
    """A crafted file: numpy.ndarray((1,), dtype('O'), b'AAAAAAAA'), an object array whose element
    pointer is the file's bytes (np.load(allow_pickle=True) and the old loader: SIGSEGV)."""
    import struct

    def g(m, n):
        return b"c" + m.encode() + b"\n" + n.encode() + b"\n"

    def s(x):
        return b"X" + struct.pack("<I", len(x)) + x.encode()

    d_obj = g("numpy", "dtype") + s("O") + b"\x89\x88\x87R"
    return _in_npy(b"\x80\x02" + g("numpy", "ndarray") + b"K\x01\x85" + d_obj + b"C\x08" + b"A" * 8 + b"\x87R.")


def _crafted_npy_cases() -> dict[str, bytes]:
    """Hand-made attacks on the loader: objects from bytes by every route numpy offers, structured
    and sub-array dtypes holding objects, sizes that do not add up, states out of order."""
    import pickle
    import warnings

    mod = np._core if hasattr(np, "_core") else np.core
    rec, scalar, frombuf = mod.multiarray._reconstruct, mod.multiarray.scalar, mod.numeric._frombuffer
    dt_o, ptrs = np.dtype(object), b"A" * 8
    base = (np.ndarray, (0,), b"b")
    struct_o = (np.dtype, ("V16", False, True), (3, "|", None, ("a", "b"), {"a": (dt_o, 0), "b": (np.dtype("f8"), 8)},
                                                 16, 8, 63))
    sub_o = (np.dtype, ("V16", False, True), (3, "|", (dt_o, (2,)), None, None, 16, 8, 63))

    class Dt:
        def __init__(self, r):
            self.r = r

        def __reduce__(self):
            return self.r

    cases = {"issue_reproducer": _issue_reproducer()}
    for proto in (2, 4, 5):
        p = f"_p{proto}"
        cases["reconstruct_object_from_bytes" + p] = _in_npy(_pickle_of((rec, base, (1, (1,), dt_o, False, ptrs)), proto))
        cases["reconstruct_object_0d_from_bytes" + p] = _in_npy(
            _pickle_of((rec, base, (1, (), dt_o, False, ptrs)), proto), shape=())
        cases["scalar_object" + p] = _in_npy(_pickle_of((scalar, (dt_o, ptrs)), proto))
        cases["scalar_object_in_list" + p] = _in_npy(pickle.dumps(
            [Dt((scalar, (dt_o, ptrs)))], protocol=proto))
        cases["frombuffer_object" + p] = _in_npy(_pickle_of((frombuf, (ptrs, dt_o, (1,), "C")), proto))
        cases["ndarray_call_object" + p] = _in_npy(_pickle_of((np.ndarray, ((1,), dt_o, ptrs)), proto))
        cases["structured_with_object" + p] = _in_npy(_pickle_of((rec, base, (1, (1,), Dt(struct_o), False,
                                                                            b"A" * 16)), proto))
        cases["subarray_of_objects" + p] = _in_npy(_pickle_of((rec, base, (1, (1,), Dt(sub_o), False, b"A" * 16)),
                                                              proto))
        cases["structured_scalar" + p] = _in_npy(_pickle_of((scalar, (Dt(struct_o), b"A" * 16)), proto))
        cases["frombuffer_structured" + p] = _in_npy(_pickle_of((frombuf, (b"A" * 16, Dt(struct_o), (1,), "C")),
                                                                proto))
        cases["huge_shape_few_bytes" + p] = _in_npy(_pickle_of((rec, base, (1, (2**40, 2**20), np.dtype("f8"), False,
                                                                             b"\0" * 8)), proto))
        cases["negative_shape" + p] = _in_npy(_pickle_of((rec, base, (1, (-1, -8), np.dtype("u1"), False, b"\0" * 8)),
                                                         proto))
        cases["object_shape_vs_list" + p] = _in_npy(_pickle_of((rec, base, (1, (2**40,), dt_o, False, [1])), proto))
        cases["bool_byte_2" + p] = _in_npy(pickle.dumps([Dt((rec, base, (1, (2,), np.dtype(bool), False, b"\2\1")))],
                                                        protocol=proto))
        cases["text_not_unicode" + p] = _in_npy(pickle.dumps(
            [Dt((rec, base, (1, (1,), np.dtype("U1"), False, b"\xff\xff\xff\xff")))], protocol=proto))
        cases["datetime" + p] = _in_npy(pickle.dumps([np.zeros(2, "M8[s]")], protocol=proto))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PendingDeprecationWarning)
            cases["matrix_subclass" + p] = _in_npy(pickle.dumps([np.matrix([[1.0]])], protocol=proto))
        cases["masked_array" + p] = _in_npy(pickle.dumps([np.ma.masked_array([1.0], [True])], protocol=proto))
        cases["code_execution" + p] = _in_npy(_pickle_of((os.system, ("true",)), proto))
        cases["bytearray_of_a_size" + p] = _in_npy(_pickle_of((bytearray, (2**40,)), proto))
        dtype_classes = [c for c in vars(np.dtypes).values() if isinstance(c, type) and issubclass(c, np.dtype)]
        obj_class = next((c for c in dtype_classes if c.__name__ == "ObjectDType"), None)
        if obj_class is not None:
            cases["dtype_class_object" + p] = _in_npy(_pickle_of(
                (rec, base, (1, (1,), Dt((obj_class, ("O8", False, True), (3, "|", None, None, None, -1, -1, 63))),
                             False, ptrs)), proto))
    # Streams no pickler writes: a dtype or an array used before (or without) its state, states given
    # twice, out-of-band buffers, lengths past the end, nesting past any recursion limit.
    g_dtype = b"cnumpy\ndtype\n"
    g_rec = b"cnumpy.core.multiarray\n_reconstruct\n"
    g_scalar = b"cnumpy.core.multiarray\nscalar\n"
    f8 = g_dtype + b"X\x02\x00\x00\x00f8\x89\x88\x87R"
    state = b"(K\x03X\x01\x00\x00\x00<NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tb"
    arr = g_rec + b"cnumpy\nndarray\nK\x00\x85C\x01b\x87R"
    streams = {
        "dtype_without_state_in_scalar": g_scalar + f8 + b"C\x08" + b"\0" * 8 + b"\x86R",
        "dtype_state_twice": f8 + state + state,
        "array_without_state": b"]" + arr + b"a",
        "array_state_twice": arr + b"(K\x01K\x01\x85" + f8 + state + b"\x89C\x08" + b"\0" * 8 + b"tb"
                             + b"(K\x01K\x01\x85" + f8 + state + b"\x89C\x08" + b"\0" * 8 + b"tb",
        "array_memo_before_state": b"]" + arr + b"q\x01h\x01a" + b"(K\x01K\x01\x85" + f8 + state + b"\x89C\x08"
                                   + b"\0" * 8 + b"tb0",
        "bare_ndarray": b"cnumpy\nndarray\n",
        "bare_dtype_function": g_dtype,
        "recipe_as_dict_key": b"}" + f8 + state + b"K\x01s",
        "recipe_in_set": b"\x80\x04\x8f(" + f8 + state + b"\x90",
        "newobj_of_stand_in": b"\x80\x02" + g_dtype + b"X\x02\x00\x00\x00f8\x85\x81",
        "out_of_band_buffer": b"\x80\x05\x97",
        "binbytes8_past_the_end": b"\x80\x04\x8e" + (2**62).to_bytes(8, "little") + b"AAAA",
        "binunicode8_past_the_end": b"\x80\x04\x8d" + (2**40).to_bytes(8, "little") + b"AAAA",
        "deep_nesting": b"\x80\x02" + b"]" * 200_000 + b"a" * 199_999,
        "deep_tuples": b"\x80\x02" + b")" + b"\x85" * 100_000,
        "tuple_holding_itself": b"]q\x00h\x00" + f8 + state + b"\x86q\x01ah\x01",
        "f8_with_fields": g_dtype + b"X\x02\x00\x00\x00f8\x89\x88\x87R(K\x03X\x01\x00\x00\x00<N(X\x01\x00\x00\x00at"
                          b"}NJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tb",
        "object_with_subarray": g_dtype + b"X\x02\x00\x00\x00O8\x89\x88\x87R(K\x03X\x01\x00\x00\x00|" + f8 + state
                                + b"K\x02\x85\x86NNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK?tb",
    }
    for name, body in streams.items():
        cases[name] = _in_npy((body if body.startswith(b"\x80") else b"\x80\x02" + body) + b".")
    # Headers that announce more than the file holds: refused before anything is allocated.
    cases["header_huge_plain"] = _in_npy(b"\0" * 64, shape=(10**12,), descr="<f8")
    cases["header_huge_object"] = _in_npy(pickle.dumps(np.empty(1, object), protocol=2), shape=(10**12,))
    cases["header_structured_object"] = _in_npy(b"\0" * 64, shape=(1,), descr=[("a", "|O"), ("b", "<f8")])
    cases["header_negative"] = _in_npy(b"\0" * 64, shape=(-8,), descr="|u1")
    return cases


def _mutations(valid: bytes, rng: np.random.Generator, n: int) -> list[bytes]:
    """`n` damaged copies of a valid .npy file's pickle: flipped bytes, cuts, inserted opcodes, deleted
    spans, other dtype strings and byte orders, other shape entries."""
    import pickletools

    start = _payload_start(valid)
    opcodes = [op.code.encode("latin1") for op in pickletools.opcodes]
    descrs = [b"O8", b"V8", b"M8", b"m8", b"U1", b"S1", b"f2", b"c8", b"i8", b"O4", b"a1", b"V0", b"S0", b"f3", b"T8"]
    out = []
    for i in range(n):
        b = bytearray(valid)
        kind = i % 8
        if kind == 0:  # flipped bytes
            for j in rng.integers(start, len(b), rng.integers(1, 9)):
                b[j] = int(rng.integers(0, 256))
        elif kind == 1:  # cut
            b = b[:int(rng.integers(start, len(b)))]
        elif kind == 2:  # inserted opcodes, with a few argument bytes
            for _ in range(int(rng.integers(1, 4))):
                j = int(rng.integers(start, len(b)))
                b[j:j] = opcodes[int(rng.integers(len(opcodes)))] + rng.integers(0, 256, int(rng.integers(0, 5)),
                                                                                  dtype=np.uint8).tobytes()
        elif kind == 3:  # a deleted span
            j = int(rng.integers(start, len(b)))
            del b[j:j + int(rng.integers(1, 64))]
        elif kind == 4:  # another dtype string (same length: the stream stays well-formed)
            spots = [m for d in (b"u1", b"f8", b"f4", b"b1", b"O8", b"i8") for m in _find_all(b, b"\x00" + d)
                     + _find_all(b, b"\x02" + d)]
            for j in rng.choice(spots, min(len(spots), int(rng.integers(1, 4))), replace=False) if spots else []:
                b[j + 1:j + 3] = descrs[int(rng.integers(len(descrs)))]
        elif kind == 5:  # another byte order, or none
            spots = _find_all(b, b"\x01\x00\x00\x00<") + _find_all(b, b"\x01\x00\x00\x00|") + \
                _find_all(b, b"\x8c\x01<") + _find_all(b, b"\x8c\x01|")
            for j in rng.choice(spots, min(len(spots), int(rng.integers(1, 3))), replace=False) if spots else []:
                b[j + (4 if b[j] == 1 else 2)] = ord(rng.choice(list("<>|=!x")))
        elif kind == 6:  # a shape entry (BININT1 48, 32, 3, ...) made huge, negative or zero
            spots = [j for v in (48, 32, 3, 10, 59, 9, 6, 8) for j in _find_all(b, bytes([0x4B, v]))]
            for j in rng.choice(spots, min(len(spots), int(rng.integers(1, 3))), replace=False) if spots else []:
                new = [b"J\xff\xff\xff\x7f", b"J\xff\xff\xff\xff", b"K\x00", b"\x8a\x08" + (2**62).to_bytes(8, "little"),
                       b"\x8a\x01\xff", b"K\x01"][int(rng.integers(6))]
                b[j:j + 2] = new
                break  # offsets after an insertion moved: one per case
        else:  # random bytes after a valid start
            cut = int(rng.integers(start, len(b)))
            b = b[:cut] + rng.integers(0, 256, int(rng.integers(1, 200)), dtype=np.uint8).tobytes()
        out.append(bytes(b))
    return out


def _find_all(b: bytes | bytearray, sub: bytes) -> list[int]:
    out, i = [], 0
    while (j := b.find(sub, i)) >= 0:
        out.append(j)
        i = j + 1
    return out


# The child: loads each path it is given (one a line on stdin) with load_npy, reads every byte of
# what it loaded (a bad pointer or size would crash here if not before), and prints one JSON line
# per file as soon as it is done, so a crash is pinned on the file being read.
_FUZZ_CHILD = r"""
import json, resource, sys
resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))  # a memory bomb is a MemoryError, not the host's OOM
import numpy as np
from viva_lerobot.errors import SourceError
from viva_lerobot.data.safe_npy import load_npy

def touch(v, depth=0):
    if depth > 200:
        return
    if isinstance(v, np.ndarray):
        if v.dtype == object:
            for x in v.reshape(-1, order="A"):
                touch(x, depth + 1)
        else:
            hash(v.tobytes()); repr(v)
    elif isinstance(v, dict):
        for k, x in v.items():
            repr(k); touch(x, depth + 1)
    elif isinstance(v, (list, tuple, set, frozenset)):
        for x in v:
            touch(x, depth + 1)
    elif isinstance(v, (np.generic, str, bytes, bytearray, int, float, complex, slice, type(None))):
        repr(v)
    else:
        raise TypeError(f"loaded an object of type {type(v).__name__}")

for line in sys.stdin:
    path = line.rstrip("\n")
    try:
        touch(load_npy(path))
        out = "loaded"
    except SourceError as e:
        msg = str(e)
        out = "clean" if msg.startswith(path) and "\n" not in msg else "other: SourceError: " + msg[:300]
    except BaseException as e:
        out = f"other: {type(e).__name__}: {str(e)[:300]}"
    print(json.dumps([path, out]), flush=True)
"""


def _load_in_children(paths: list[Path], batch: int = 150) -> dict[str, str]:
    """Outcome per path: loaded / clean / other: ... / crash: signal N. A batch runs in one child; when
    the child dies, every file it had not reported is rerun alone, so the crash is pinned exactly."""
    def run(chunk: list[Path]) -> tuple[dict[str, str], int]:
        r = subprocess.run([PY, "-c", _FUZZ_CHILD], input="".join(f"{p}\n" for p in chunk), capture_output=True,
                           text=True, env=_env(OPENBLAS_NUM_THREADS="1"), cwd=ROOT, timeout=300)
        done = {}
        for line in r.stdout.splitlines():
            path, out = json.loads(line)
            done[path] = out
        return done, r.returncode

    outcomes: dict[str, str] = {}
    for i in range(0, len(paths), batch):
        chunk = paths[i:i + batch]
        done, rc = run(chunk)
        outcomes.update(done)
        if rc != 0:
            for p in chunk:
                if str(p) not in done:
                    alone, rc1 = run([p])
                    outcomes[str(p)] = alone.get(str(p), f"crash: {'signal ' + str(-rc1) if rc1 < 0 else f'exit {rc1}'}")
    return outcomes


def test_fuzz_safe_npy_in_child_processes(tmp_path):
    """Random and mutated pickles of real COG and kitchen files, and the crafted attacks above: each
    file is loaded, or a one-line SourceError naming it; never another exception, never a crash."""
    rng = np.random.default_rng(29)
    bases = {"cog_npsave": _npy_bytes(_cog_trajectories()), "cog_p2": _npy_bytes(_cog_trajectories(), 2),
             "cog_p4": _npy_bytes(_cog_trajectories(), 4), "cog_p5": _npy_bytes(_cog_trajectories(), 5),
             "kitchen_npsave": _npy_bytes(_kitchen_dict()), "kitchen_p5": _npy_bytes(_kitchen_dict(), 5)}
    bases["cog_numpy_other_names"] = _other_numpy_names(bases["cog_npsave"])
    cases = {f"crafted_{k}": v for k, v in _crafted_npy_cases().items()}
    for name, valid in bases.items():
        cases[f"{name}_valid"] = valid
        for j, b in enumerate(_mutations(valid, rng, 160)):
            cases[f"{name}_mut{j}"] = b
    for j in range(40):
        cases[f"random_{j}"] = bases["cog_npsave"][:int(rng.integers(10, 200))] + rng.integers(0, 256, int(rng.integers(1, 3000)),
                                                                                  dtype=np.uint8).tobytes()
    paths = []
    for name, blob in cases.items():
        p = tmp_path / f"{name}.npy"
        p.write_bytes(blob)
        paths.append(p)
    t0 = time.monotonic()
    outcomes = _load_in_children(paths)
    by_name = {p.stem: outcomes[str(p)] for p in paths}
    kinds = ["loaded", "clean", "other", "crash"]
    counts = {k: sum(v.split(":")[0] == k for v in by_name.values()) for k in kinds}
    crafted = {k: v for k, v in by_name.items() if k.startswith("crafted_")}
    print(f"\nsafe_npy fuzz: {len(cases)} files ({len(crafted)} crafted attacks, {len(cases) - len(crafted)} random "
          f"and mutated COG/kitchen pickles) in {time.monotonic() - t0:.0f} s: " +
          ", ".join(f"{counts[k]} {k}" for k in kinds))
    bad = {k: v for k, v in by_name.items() if v.split(":")[0] not in ("loaded", "clean")}
    assert not bad, "\n".join(f"{k}: {v}" for k, v in bad.items())
    assert all(by_name[f"{n}_valid"] == "loaded" for n in bases)
    # Every crafted attack is refused (none of them is a file a converter could use).
    assert all(v == "clean" for v in crafted.values()), {k: v for k, v in crafted.items() if v != "clean"}


# --------------------------------------------------------------------------- NaN and out-of-range values


def test_nan_goals_images_and_weights_are_one_line_errors(tmp_path, reference_run, pointmaze_small):
    """NaN goal states (viva-rl's --goal.state, the reward model's goal_state), NaN float
    images in a COG file, kitchen float images outside [0, 1], NaN weights given to viva-eval-value:
    each is one line naming the flag or the file, where they used to run on (NaN rewards, black frames,
    silent clipping, a Spearman of 0.0)."""
    from lerobot.rewards import make_reward_model, make_reward_model_config
    from safetensors.torch import load_file, save_file

    import viva_lerobot.rewards  # noqa: F401  (registers viva_icvf with lerobot)
    from viva_lerobot.icvf.model import ICVFValue
    from viva_lerobot.rl.prior import GoalConfig, goal_observation

    final = reference_run / "final"
    dim = tuple(ICVFValue.from_pretrained(final).config.obs_shape)
    nan_goal = [float("nan")] + [0.0] * (dim[0] - 1)
    with pytest.raises(VivaError, match=r"--goal.state holds NaN"):
        goal_observation(GoalConfig(state=nan_goal), "observation.state", dim, trained_on=[])
    with pytest.raises(VivaError, match=r"goal_state holds NaN"):
        make_reward_model(make_reward_model_config("viva_icvf", value_path=str(final), goal_state=nan_goal))
    # NaN weights
    bad = tmp_path / "nan_value"
    shutil.copytree(final, bad)
    weights = load_file(bad / "model.safetensors")
    first = sorted(k for k, v in weights.items() if v.is_floating_point())[0]
    weights[first].view(-1)[0] = float("nan")
    save_file(weights, bad / "model.safetensors")
    (bad / "checksums.json").unlink()  # as a value saved before checksums (else the checksum speaks first)
    r = _run("eval_value", f"--value.path={bad}", f"--dataset.root={pointmaze_small}", f"--output_dir={tmp_path / 'e'}")
    assert _is_clean_error(r, "viva-eval-value", str(bad / "model.safetensors")) and "NaN" in r.stderr, r.stderr[-2000:]
    assert not (tmp_path / "e").exists()
    # A COG file whose float images hold a NaN
    trajs = _cog_trajectories()
    for o in trajs[1]["observations"]:
        o["image"] = o["image"] / 255.0
    trajs[1]["observations"][1]["image"][3, 4, 0] = np.nan
    cog = tmp_path / "nan_images.npy"
    cog.write_bytes(_npy_bytes(trajs))
    r = _run("convert", "--source.type=cog", f"--source.path={cog}", "--source.task=t", f"--dataset.root={tmp_path / 'c'}",
             "--progress=false")
    assert _is_clean_error(r, "viva-convert", str(cog)) and "NaN" in r.stderr, r.stderr[-2000:]
    assert not (tmp_path / "c").exists()
    # Kitchen float images below 0 (or NaN): not clipped silently
    for name, fill in (("negative", -0.2), ("nan", np.nan)):
        d = _kitchen_dict()
        d["observations"]["image"] = d["observations"]["image"] / 255.0
        d["observations"]["image"][2, 0, 0, 0] = fill
        src = tmp_path / f"kitchen_{name}.npy"
        src.write_bytes(_npy_bytes(d))
        r = _run("convert", "--source.type=franka_kitchen", "--source.task=hinge", f"--source.path={src}",
                 f"--dataset.root={tmp_path / 'k'}", "--progress=false")
        assert _is_clean_error(r, "viva-convert", str(src)) and "observations/image" in r.stderr, r.stderr[-2000:]
        assert not (tmp_path / "k").exists()


# --------------------------------------------------------------------------- COG and kitchen structures


def test_cog_and_kitchen_structures_that_used_to_be_tracebacks(tmp_path):
    """Structures of COG and kitchen files that raised a traceback; now each
    converts (agent_infos that are not a list of dicts: not converted anyway) or is one line naming
    the file, with nothing written."""
    def cog(change) -> list[dict]:
        trajs = _cog_trajectories()
        change(trajs[0])
        return trajs

    def ragged_state(t):
        t["observations"][0]["state"] = [1.0, [2.0, 3.0]]

    cases = {
        "agent_infos_array": (cog(lambda t: t.update(agent_infos=np.zeros(3))), "converted"),
        "agent_infos_int": (cog(lambda t: t.update(agent_infos=7)), "converted"),
        "string_actions": (cog(lambda t: t.update(actions=["left"] * 3)), "actions[0]"),
        "string_rewards": (cog(lambda t: t.update(rewards=["high"] * 3)), "reward"),
        "observations_dict": (cog(lambda t: t.update(observations={"image": 1, "state": 2, "x": 3})),
                              "not per-step lists"),
        "ragged_state": (cog(ragged_state), "state"),
        "info_key_with_slash": (cog(lambda t: [i.update({"a/b": np.bool_(True)}) for i in t["env_infos"]]), "'a/b'"),
        "zero_length_state": (cog(lambda t: [o.update(state=np.zeros(0)) for o in t["observations"]]), "at least one"),
    }
    outcomes = {}
    for name, (trajs, expect) in cases.items():
        src = tmp_path / f"{name}.npy"
        src.write_bytes(_npy_bytes(trajs))
        out = tmp_path / f"out_{name}"
        r = _run("convert", "--source.type=cog", f"--source.path={src}", "--source.task=t", f"--dataset.root={out}",
                 "--progress=false")
        if expect == "converted":
            outcomes[name] = "converted" if r.returncode == 0 else r.stderr[-1500:]
        else:
            ok = _is_clean_error(r, "viva-convert", str(src)) and expect in r.stderr and not out.exists()
            outcomes[name] = expect if ok else r.stderr[-1500:]
    d = _kitchen_dict()
    mixed = {**{k: v for k, v in d.items() if k != "dones_float"}, 3: "int key"}
    for name, data, expect in (("kitchen_mixed_keys", mixed, "missing key(s) ['dones_float']"),
                               ("kitchen_string_actions", {**d, "actions": np.array(["a"] * 6)}, "actions is not a numeric")):
        src = tmp_path / f"{name}.npy"
        src.write_bytes(_npy_bytes(data))
        r = _run("convert", "--source.type=franka_kitchen", "--source.task=hinge", f"--source.path={src}",
                 f"--dataset.root={tmp_path / name}", "--progress=false")
        ok = _is_clean_error(r, "viva-convert", str(src)) and expect in r.stderr
        outcomes[name] = expect if ok else r.stderr[-1500:]
    wrong = {k: v for k, v in outcomes.items() if v not in ("converted", *(e for _, e in cases.values()),
                                                              "missing key(s) ['dones_float']", "actions is not a numeric")}
    assert not wrong, "\n\n".join(f"{k}: {v}" for k, v in wrong.items())


# --------------------------------------------------------------------------- JSON files, logs, schedules, paths


def test_json_of_the_wrong_kind_is_one_line_naming_the_file(tmp_path, reference_run, pointmaze_small):
    """A config.json that is a JSON list given to the reward model as pretrained_path,
    a meta/info.json or meta/viva.json that is a list given to viva-merge-meta: one line naming the
    file (they were AttributeError tracebacks), nothing written."""
    from lerobot.rewards import make_reward_model, make_reward_model_config

    import viva_lerobot.rewards  # noqa: F401  (registers viva_icvf with lerobot)

    for name, text in (("list", "[1, 2]"), ("not_json", "{oops")):
        bad = tmp_path / f"value_{name}"
        shutil.copytree(reference_run / "final", bad)
        (bad / "config.json").write_text(text)
        with pytest.raises(VivaError, match=str(bad / "config.json")):
            make_reward_model(make_reward_model_config("viva_icvf", pretrained_path=str(bad), device="cpu"))
    merged, part = tmp_path / "merged", tmp_path / "part"
    for rel in ("meta/info.json", "meta/viva.json"):
        for d in (merged, part):
            shutil.rmtree(d, ignore_errors=True)
            shutil.copytree(pointmaze_small, d)
        (part / rel).write_text("[1, 2]")
        before = _tree(merged)
        r = _run("merge_meta", f"--dataset.root={merged}", f"--parts=[{part}]")
        assert _is_clean_error(r, "viva-merge-meta", str(part / rel)), (rel, r.stderr[-2000:])
        assert _tree(merged) == before, rel


def test_a_damaged_log_is_one_line_on_resume_and_nothing_is_written(tmp_path, reference_run, pointmaze_small):
    """A log.jsonl that is not JSON lines in a viva-train or viva-rl output folder,
    on --resume: one line naming it, and the folder is left as it was (viva-train died with a
    JSONDecodeError after writing its config; viva-rl appended to the damaged log and ran on). A last
    line cut short by a kill (no newline) is not damage: it is dropped."""
    run = tmp_path / "train"
    shutil.copytree(reference_run, run, symlinks=True)
    (run / "log.jsonl").write_text((run / "log.jsonl").read_text() + "this is not json\n")
    before = _tree(run)
    r = _run("train", f"--dataset.root={pointmaze_small}", f"--output_dir={run}", *TRAIN_ARGS, "--resume=true",
             "--steps=250")
    assert _is_clean_error(r, "viva-train", str(run / "log.jsonl")), r.stderr[-2000:]
    assert _tree(run) == before
    rl = tmp_path / "rl"
    rl.mkdir()
    (rl / "log.jsonl").write_bytes(b'{"event": "start", "step": 0}\n\x89PNG garbage\n')
    before = _tree(rl)
    args = ["--method=sac", "--env.maze=umaze", "--env.episode_length=10", "--steps=20", "--start_training=10",
            "--eval_freq=20", "--eval_episodes=1", "--agent.num_critics=2", "--agent.hidden_dims=[16,16]",
            "--agent.batch_size=8", f"--output_dir={rl}", "--progress=false", "--resume=true"]
    r = _run("rl", *args)
    assert _is_clean_error(r, "viva-rl", str(rl / "log.jsonl")), r.stderr[-2000:]
    assert _tree(rl) == before
    # A torn last line (a kill in the middle of a write) is dropped; the run resumes.
    (rl / "log.jsonl").write_text('{"event": "start", "step": 0}\n{"success": 0.0, "st')
    r = _run("rl", *args)
    assert r.returncode == 0, r.stderr[-2000:]
    records = [json.loads(line) for line in (rl / "log.jsonl").read_text().splitlines()]
    assert [rec.get("event") for rec in records[:2]] == ["start", "start"] and records[-1]["step"] == 20


@pytest.mark.parametrize("steps", ["0", "-5"])
def test_rl_with_no_steps_is_one_line_and_writes_nothing(tmp_path, steps):
    """viva-rl --steps=0 left config.yaml and log.jsonl behind; --steps=-5 too."""
    out = tmp_path / "rl"
    r = _run("rl", f"--steps={steps}", f"--output_dir={out}", "--progress=false")
    assert _is_clean_error(r, "viva-rl", f"--steps must be a positive integer, got {steps}"), r.stderr[-2000:]
    assert len([line for line in r.stderr.splitlines() if line.strip()]) == 1, r.stderr[-2000:]
    assert not out.exists()


def test_output_paths_that_cannot_be_written_are_one_line_before_anything_is_written(tmp_path, pointmaze_small):
    """A --root or --output_dir with a name over 255 bytes, below a regular
    file, in a folder nothing can be created in, or (a dataset root) with glob characters that lerobot
    cannot read back: one line naming the flag, exit 2, nothing written (they were OSError tracebacks,
    or, for "[", a dataset written and then refused)."""
    small = ["--source.type=pointmaze", "--source.episodes=2", "--source.episode_length=10", "--progress=false"]
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    long_name = tmp_path / ("n" * 300)
    unwritable = Path("/proc/viva-no-such-dir")  # nothing can be created in /proc, not even by root
    cases = {"long": (long_name / "ds", "300 bytes long"), "long_last": (long_name, "300 bytes long"),
             "below_file": (a_file / "ds", f"{a_file} is a file"), "unwritable": (unwritable / "ds", "/proc"),
             "glob": (tmp_path / "runs[1]" / "ds", "glob")}
    for name, (root, needle) in cases.items():
        r = _run("convert", *small, f"--dataset.root={root}")
        assert _is_clean_error(r, "viva-convert", "--dataset.root=") and needle in r.stderr, (name, r.stderr[-2000:])
    for name in ("long", "below_file", "unwritable"):
        out, needle = cases[name]
        r = _run("train", f"--dataset.root={pointmaze_small}", f"--output_dir={out}", *TRAIN_ARGS, "--steps=2")
        assert _is_clean_error(r, "viva-train", "--output_dir=") and needle in r.stderr, (name, r.stderr[-2000:])
        r = _run("rl", "--steps=2", f"--output_dir={out}")
        assert _is_clean_error(r, "viva-rl", "--output_dir=") and needle in r.stderr, (name, r.stderr[-2000:])
    assert set(os.listdir(tmp_path)) <= {"a_file", "viva-cache"}, os.listdir(tmp_path)
    # A read-only folder: root ignores permission bits, so a read-only bind mount in a private mount
    # namespace stands for it (where unshare is allowed; elsewhere the /proc case above stands alone).
    ro, src = tmp_path / "ro", tmp_path / "ro_src"
    ro.mkdir()
    src.mkdir()
    script = (f"mount --bind -o ro {src} {ro} && exec {PY} -m viva_lerobot.scripts.convert "
              + " ".join(small) + f" --dataset.root={ro / 'ds'}")
    probe = subprocess.run(["unshare", "-m", "sh", "-c", f"mount --bind -o ro {src} {ro}"], capture_output=True,
                           check=False)
    if probe.returncode != 0:
        pytest.skip("no private mount namespace here for the read-only folder case")
    r = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, env=_env(), cwd=ROOT,
                       timeout=120, check=False)
    assert _is_clean_error(r, "viva-convert", f"nothing can be written in {ro}"), r.stderr[-2000:]
    assert "Read-only file system" in r.stderr and not any(src.iterdir())


# ------------------------------------------------------------- number lists, checksums, temp files


def test_number_lists_parse_in_the_form_the_help_shows_and_in_the_bracket_form(capsys):
    """--help shows `--agent.hidden_dims int [int, ...]`, but only '[32,32]' parsed (`32 32` was an
    unrecognized argument, `32,32` "Couldn't parse ','"): every form parses now, and a flag that is
    not a list of numbers is left alone."""
    from viva_lerobot.rl.config import RLConfig
    from viva_lerobot.scripts import cli

    with pytest.raises(SystemExit):
        cli.parse("viva-rl", RLConfig, ["--help"])
    assert "--agent.hidden_dims int [int, ...]" in capsys.readouterr().out
    for form in (["--agent.hidden_dims", "16", "24"], ["--agent.hidden_dims=16,24"], ["--agent.hidden_dims=16 24"],
                 ["--agent.hidden_dims=(16, 24)"], ["--agent.hidden_dims=[16,24]"]):
        cfg = cli.parse("viva-rl", RLConfig, [*form, "--steps=7"])
        assert tuple(cfg.agent.hidden_dims) == (16, 24) and cfg.steps == 7, form
    cfg = cli.parse("viva-rl", RLConfig, ["--goal.state", "-1", "2.5", "--jsrl.bc_hidden=8"])
    assert cfg.goal.state == [-1.0, 2.5] and tuple(cfg.jsrl.bc_hidden) == (8,)
    r = _run("rl", "--agent.hidden_dims=a,b")
    assert _is_clean_error(r, "viva-rl", "agent.hidden_dims"), r.stderr[-2000:]


def test_a_flipped_byte_in_a_saved_value_is_one_line_naming_the_file(tmp_path, reference_run, pointmaze_small):
    """final/model.safetensors had no checksum (the checkpoints have one), so a byte
    flipped inside a tensor loaded silently as another value. save_pretrained writes checksums.json;
    every local load checks it (viva-eval-value, --init_from, the reward model's value_path)."""
    from viva_lerobot.icvf.model import ICVFValue

    final = reference_run / "final"
    assert json.loads((final / "checksums.json").read_text()).keys() == {"model.safetensors"}
    bad = tmp_path / "value"
    shutil.copytree(final, bad)
    weights = bad / "model.safetensors"
    blob = bytearray(weights.read_bytes())
    blob[-5] ^= 0x01  # inside the last tensor's data: the file still parses and the values stay finite
    weights.write_bytes(bytes(blob))
    with pytest.raises(VivaError, match=rf"{weights}: damaged \(its sha256"):
        ICVFValue.from_pretrained(bad)
    r = _run("eval_value", f"--value.path={bad}", f"--dataset.root={pointmaze_small}", f"--output_dir={tmp_path / 'e'}")
    assert _is_clean_error(r, "viva-eval-value", str(weights)) and "sha256" in r.stderr, r.stderr[-2000:]
    assert not (tmp_path / "e").exists()
    # The intact copy still loads, and so does a value saved before checksums existed.
    ICVFValue.from_pretrained(final)
    (bad / "checksums.json").unlink()
    ICVFValue.from_pretrained(bad)


def test_maze_envs_leave_no_xml_in_the_temp_folder(tmp_path, monkeypatch):
    """Every maze env left an ant_maze<time>.xml in the temp folder (gymnasium-robotics'
    Maze.make_maze writes it and never removes it): made and closed here, they leave none."""
    import tempfile

    from viva_lerobot.converters.pointmaze import make_pointmaze_env
    from viva_lerobot.rl.envs import FlatMazeEnv, MazeEnvConfig

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    envs = [FlatMazeEnv(MazeEnvConfig(robot="point", maze="umaze")), FlatMazeEnv(MazeEnvConfig(robot="ant", maze="umaze")),
            make_pointmaze_env("medium")]
    for env in envs:
        env.reset(seed=0)
        env.step(env.action_space.sample())
        env.close()
    assert sorted(os.listdir(tmp)) == []


# --------------------------------------------------------------------------- fuzz: the newer commands and inputs


def _few_bad_bytes(valid: bytes, rng: np.random.Generator) -> dict[str, bytes]:
    """Four damaged copies of a small file: empty, random, cut in half, 16 bytes flipped."""
    flipped = bytearray(valid)
    for i in rng.integers(0, len(valid), 16):
        flipped[i] ^= 0xFF
    return {"empty": b"", "random_100": rng.integers(0, 256, 100, dtype=np.uint8).tobytes(),
            "truncated_half": valid[:len(valid) // 2], "bytes_flipped": bytes(flipped)}


def _fuzz_call(kind: str, fn, must_name: str) -> str:
    """Call `fn`: 'clean' for a one-line VivaError naming `must_name`, 'converted' when it accepts the input
    (it was still valid), else a description; counted in FUZZ_RESULTS."""
    try:
        fn()
        outcome = "converted"
    except VivaError as e:
        text = str(e)
        outcome = "clean" if must_name in text and "\n" not in text else f"VivaError not naming {must_name}: {text}"
    except Exception as e:  # noqa: BLE001  (what the fuzz looks for)
        outcome = f"{type(e).__name__}: {' '.join(str(e).split())[:300]}"
    FUZZ_RESULTS.setdefault(kind, []).append(outcome)
    return outcome


def test_fuzz_cog_kitchen_and_d4rl_files(tmp_path):
    """COG and Franka-kitchen .npy files (random bytes, cuts, flipped bytes, empty) and a folder given
    as --source.path of the three file sources (h5py's error for one was several lines)."""
    rng = np.random.default_rng(5)
    results = {}
    for kind, data, args in (("cog", _npy_bytes(_cog_trajectories()), ["--source.type=cog", "--source.task=t"]),
                             ("franka_kitchen", _npy_bytes(_kitchen_dict()),
                              ["--source.type=franka_kitchen", "--source.task=hinge"])):
        src = tmp_path / f"{kind}.npy"
        for name, blob in [*_bad_bytes(data, rng).items(), ("empty", b"")]:
            src.write_bytes(blob)
            results[f"{kind}_{name}"] = _fuzz_convert(kind, tmp_path, [*args, f"--source.path={src}"], str(src))
        src.unlink()
    folder = tmp_path / "a_folder"
    folder.mkdir()
    for kind, args in (("cog", ["--source.type=cog", "--source.task=t"]),
                       ("franka_kitchen", ["--source.type=franka_kitchen", "--source.task=hinge"]),
                       ("d4rl_maze", ["--source.type=d4rl_maze"])):
        results[f"{kind}_folder"] = _fuzz_convert(kind, tmp_path, [*args, f"--source.path={folder}"], str(folder))
    others = {k: v for k, v in results.items() if v not in ("clean", "converted")}
    assert not others, others
    for name in ("cog_random_20000", "franka_kitchen_random_20000", "cog_empty", "d4rl_maze_folder"):
        assert results[name] == "clean", (name, results[name])


def test_fuzz_roboverse_options(tmp_path):
    """Bad options of the RoboVerse generator: one line naming the flag, before anything is generated
    (a NaN --source.scale was a traceback, --source.steps=0 silently meant the default)."""
    base = ["--source.type=roboverse", "--source.dataset=pickplace_prior", "--source.episodes=1"]
    cases = {"unknown_env": ["--source.type=roboverse", "--source.env=NoSuch-v0", "--source.policy=grasp",
                             "--source.episodes=1"],
             "unknown_dataset": ["--source.type=roboverse", "--source.dataset=nosuch"],
             "nothing_set": ["--source.type=roboverse"],
             "negative_episodes": [*base, "--source.episodes=-3"], "zero_steps": [*base, "--source.steps=0"],
             "negative_noise": [*base, "--source.noise=-1"], "nan_scale": [*base, "--source.scale=nan"],
             "unknown_policy": [*base, "--source.policy=nosuch"], "unknown_accept_key": [*base, "--source.accept_key=x"],
             "zero_shard_episodes": [*base, "--source.shard_episodes=0"]}
    results = {name: _fuzz_convert("roboverse", tmp_path, args, "--source.") for name, args in cases.items()}
    assert all(v == "clean" for v in results.values()), results


def test_fuzz_goal_files_and_reward_models(tmp_path, reference_run):
    """Goal files (.npy and .png) of viva-rl's --goal.file, and the reward model's folders (a value given
    as pretrained_path, a saved viva_icvf reward model) with damaged config.json or weights: loaded,
    or one line naming the file (damaged weights of a saved reward model were a SafetensorError)."""
    import cv2
    from lerobot.rewards import make_reward_model, make_reward_model_config

    import viva_lerobot.rewards  # noqa: F401  (registers viva_icvf with lerobot)
    from viva_lerobot.rl.prior import GoalConfig, goal_observation

    rng = np.random.default_rng(6)
    results = {}
    buf = __import__("io").BytesIO()
    np.save(buf, np.arange(4, dtype=np.float32))
    png = cv2.imencode(".png", np.full((16, 16, 3), 90, np.uint8))[1].tobytes()
    for suffix, valid, key, shape in ((".npy", buf.getvalue(), "observation.state", (4,)),
                                      (".png", png, "observation.image", (16, 16, 3))):
        for name, blob in _bad_bytes(valid, rng).items():
            p = tmp_path / f"goal_{name}{suffix}"
            p.write_bytes(blob)
            results[f"goal{suffix}_{name}"] = _fuzz_call(
                "goal_file", lambda p=p, key=key, shape=shape: goal_observation(GoalConfig(file=p), key, shape,
                                                                                trained_on=[]), str(p))
    final = reference_run / "final"
    model = make_reward_model(make_reward_model_config("viva_icvf", value_path=str(final), goal_state=[0.0] * 4,
                                                       device="cpu"))
    saved = tmp_path / "reward_model"
    model.save_pretrained(saved)
    for what, folder in (("value", final), ("saved", saved)):
        for file in ("config.json", "model.safetensors"):
            for name, blob in _few_bad_bytes((folder / file).read_bytes(), rng).items():
                d = tmp_path / f"rm_{what}_{file}_{name}"
                shutil.copytree(folder, d)
                (d / file).write_bytes(blob)
                cfg = make_reward_model_config("viva_icvf", pretrained_path=str(d), device="cpu",
                                               goal_state=[0.0] * 4 if what == "value" else None)
                results[f"reward_{what}_{file}_{name}"] = _fuzz_call("reward_model", lambda c=cfg: make_reward_model(c),
                                                                     str(d))
    others = {k: v for k, v in results.items() if v not in ("clean", "converted")}
    assert not others, others
    assert results["reward_saved_model.safetensors_random_100"] == "clean"


def test_fuzz_train_and_rl_output_folders(tmp_path, reference_run, pointmaze_small):
    """Damaged files in a viva-train or viva-rl output folder on --resume (the log, metrics.json, a
    checkpoint's state, optimiser, RNG or agent files): resumed, or one line naming the file with the folder left as it was."""
    rng = np.random.default_rng(7)
    results = {}

    def outcome(kind: str, command: str, r, folder: Path, before: dict, must: Path) -> str:
        if r.returncode == 0:
            out = "converted"
        elif _is_clean_error(r, command, str(must)) and _tree(folder) == before:
            out = "clean"
        else:
            out = f"exit {r.returncode}: {r.stderr[-1500:]}"
        FUZZ_RESULTS.setdefault(kind, []).append(out)
        return out

    for rel in ("log.jsonl", "metrics.json", "checkpoints/000000240/state.json",
                "checkpoints/000000240/optimizer.json", "checkpoints/000000240/rng.safetensors"):
        for name, blob in _few_bad_bytes((reference_run / rel).read_bytes(), rng).items():
            run = tmp_path / f"train_{rel.replace('/', '_')}_{name}"
            shutil.copytree(reference_run, run, symlinks=True)
            if rel != "metrics.json":  # an unfinished run, so that the resume reads the damaged file
                shutil.rmtree(run / "final")
                (run / "metrics.json").unlink()
            (run / rel).write_bytes(blob)
            before = _tree(run)
            r = _run("train", f"--dataset.root={pointmaze_small}", f"--output_dir={run}", *TRAIN_ARGS, "--resume=true")
            results[f"train_{rel}_{name}"] = outcome("train_output", "viva-train", r, run, before, run / rel)
    rl_args = ["--method=sac", "--env.maze=umaze", "--env.episode_length=10", "--steps=20", "--start_training=10",
               "--eval_freq=20", "--eval_episodes=1", "--agent.num_critics=2", "--agent.hidden_dims=[16,16]",
               "--agent.batch_size=8", "--progress=false"]
    done = tmp_path / "rl_done"
    assert _run("rl", *rl_args, f"--output_dir={done}").returncode == 0
    # An unfinished run with a checkpoint (step 10): killed at its 15th step, in this process.
    from viva_lerobot.rl import runner
    from viva_lerobot.rl.config import RLConfig
    from viva_lerobot.scripts import cli

    unfinished = tmp_path / "rl_unfinished"
    insert, calls = runner.ReplayBuffer.insert, {"n": 0}

    def dies_at_step_15(self, *args, **kw):
        calls["n"] += 1
        if calls["n"] == 15:
            raise KeyboardInterrupt
        return insert(self, *args, **kw)

    runner.ReplayBuffer.insert = dies_at_step_15
    try:
        with pytest.raises(KeyboardInterrupt):
            runner.run(cli.parse("viva-rl", RLConfig, [*rl_args, "--save_freq=10", f"--output_dir={unfinished}"]))
    finally:
        runner.ReplayBuffer.insert = insert
    assert json.loads((unfinished / "checkpoint" / "state.json").read_text())["step"] == 10
    for rel in ("log.jsonl", "metrics.json", "checkpoint/agent.json", "checkpoint/agent.safetensors"):
        source = unfinished if rel.startswith("checkpoint/") else done
        for name, blob in _few_bad_bytes((source / rel).read_bytes(), rng).items():
            out = tmp_path / f"rl_{rel.replace('/', '_')}_{name}"
            shutil.copytree(source, out)
            if rel == "log.jsonl":  # an unfinished run, so that the resume reads the damaged file
                (out / "metrics.json").unlink()
            (out / rel).write_bytes(blob)
            before = _tree(out)
            r = _run("rl", *rl_args, *(["--save_freq=10"] if source is unfinished else []), f"--output_dir={out}",
                     "--resume=true")
            results[f"rl_{rel}_{name}"] = outcome("rl_output", "viva-rl", r, out, before, out / rel)
    others = {k: v for k, v in results.items() if v not in ("clean", "converted")}
    assert not others, "\n\n".join(f"{k}: {v}" for k, v in others.items())
    assert results["train_log.jsonl_random_100"] == "clean" and results["rl_metrics.json_random_100"] == "clean"


# --------------------------------------------------------------------------- the newer commands' promise (outputs,
# saved configs, numbers; docs/reliability.md, viva_lerobot/outputs.py)


@pytest.fixture(scope="module")
def saved_agent(tmp_path_factory) -> Path:
    """A viva-rl agent saved by the real command (a few maze steps, no update: what matters is the folder)."""
    out = tmp_path_factory.mktemp("agent") / "run"
    r = _run("rl", "--method=sac", "--env.maze=umaze", "--env.episode_length=20", "--steps=20", "--start_training=1000",
             "--eval_freq=20", "--eval_episodes=1", "--agent.num_critics=2", "--agent.hidden_dims=[8,8]",
             "--agent.precision=no", f"--output_dir={out}", "--progress=false")
    assert r.returncode == 0, r.stderr[-2000:]
    return out / "agent_final"


def _snapshot(*folders: Path) -> dict[str, bytes]:
    """Every file under `folders` (links not followed) and its bytes: what a refused command must leave as it was."""
    files = {}
    for folder in folders:
        for p in sorted(Path(folder).rglob("*")):
            if p.is_file() and not p.is_symlink():
                files[str(p)] = p.read_bytes()
    return files




def test_no_command_replaces_an_input_or_a_file_it_did_not_write(tmp_path, reference_run, pointmaze_small, saved_agent):
    """Every output path of viva-progress, viva-report-card, viva-eval-policy, viva-eval-value and viva-merge-meta:
    inside or equal to an input, a file of the user's, a folder where a file goes, a file where a folder goes,
    a symlink loop: each one line and exit 2 before any work, and no byte of anything changed."""
    data = tmp_path / "data"
    shutil.copytree(pointmaze_small, data)
    value = tmp_path / "value"
    shutil.copytree(reference_run / "final", value)
    agent = tmp_path / "agent"
    shutil.copytree(saved_agent, agent)
    user = tmp_path / "user"
    user.mkdir()
    (user / "notes.txt").write_text("mine")
    for name in ("report_card.json", "trace.json", "eval_metrics.json", "value_metrics.json"):
        (user / name).write_text("mine too")
    (user / "a_file").write_text("a file, not a folder")
    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    parquet = next((data / "data").rglob("*.parquet"))
    pv = ["--value.path=" + str(value), "--dataset.root=" + str(data)]
    cases = [
        ("progress", [*pv, f"--output_path={parquet}"], "lies inside the dataset"),
        ("progress", [*pv, f"--output_path={data / 'meta' / 'info.json'}"], "lies inside the dataset"),
        ("progress", [*pv, f"--output_path={data / 'README.md'}"], "lies inside the dataset"),  # a file of the dataset
        ("progress", [*pv, f"--output_path={value / 'model.safetensors'}"], "lies inside the value"),
        ("progress", [*pv, f"--output_path={user / 'notes.txt'}"], "did not write"),
        ("progress", [*pv, f"--output_path={user}"], "is a folder"),
        ("progress", [*pv, f"--output_path={data}"], "that is the dataset"),
        ("progress", [*pv, f"--output_path={loop}"], "symlink loop"),
        ("progress", [f"--value.path={value}", f"--dataset.root={loop}"], "symlink loop"),
        ("progress", [*pv, "--goal.state=[0,0,0,0]", f"--goal.dataset.root={data}"], "the goal is given 2 ways"),
        ("report_card", [*pv, "--goal.state=[0,0,0,0]", "--success_episodes=[0]", f"--output_dir={user}"],
         "holds report_card.json, which viva-report-card did not write"),
        ("report_card", [*pv, "--goal.state=[0,0,0,0]", "--success_episodes=[0]", f"--output_dir={user / 'a_file'}"],
         "is a file"),
        ("report_card", [*pv, "--goal.state=[0,0,0,0]", "--success_episodes=[0]", f"--output_dir={data / 'meta'}"],
         "lies inside the dataset"),
        ("report_card", [*pv, "--goal.state=[0,0,0,0]", "--success_episodes=[0]", f"--output_dir={value}"],
         "that is the value"),
        ("eval_policy", [f"--policy.path={agent}", f"--trace_dir={user}"], "holds trace.json"),
        ("eval_policy", [f"--policy.path={agent}", f"--trace_dir={user / 'a_file'}"], "is a file"),
        ("eval_policy", [f"--policy.path={agent}", f"--trace_dir={agent}"], "that is the agent"),
        ("eval_policy", [f"--policy.path={agent}", f"--output_dir={user}"], "holds eval_metrics.json"),
        ("eval_policy", [f"--policy.path={agent}", "--seed=-5"], "--seed must be an integer"),
        ("eval_value", [*pv, f"--output_dir={user}"], "holds value_metrics.json"),
        ("eval_value", [*pv, f"--output_dir={value / 'eval'}"], "lies inside the value"),
        ("merge_meta", [f"--dataset.root={data}", f"--parts=[{data}]"], "names the merged dataset itself"),
        ("rl", ["--method=rlpd", f"--dataset.root={data}", f"--output_dir={data / 'run'}", "--steps=10"],
         "lies inside the prior dataset"),
        ("train", [f"--dataset.root={data}", f"--output_dir={data / 'meta' / 'run'}", "--steps=3"], "lies inside the dataset"),
        ("sweep", ["--recipe=rl_pointmaze_corrupt", f"--results_dir={tmp_path}", "--launch=false"],
         "holds table.md, which viva-sweep did not write"),
        ("sweep", ["--recipe=rl_pointmaze_corrupt", "--seeds=[-1]", "--launch=false"], "--seeds must be an integer"),
        ("demo", [f"--output_dir={user}"], "holds report.md, which viva-demo did not write"),
        ("demo", [f"--output_dir={user / 'a_file'}"], "is a file"),
    ]
    (tmp_path / "pointmaze_corrupt").mkdir()
    (tmp_path / "pointmaze_corrupt" / "table.md").write_text("my own table")
    (user / "report.md").write_text("my report")
    before = _snapshot(data, value, agent, user, tmp_path / "pointmaze_corrupt")
    failures = []
    for module, args, needle in cases:
        r = _run(module, *args)
        command = f"viva-{module.replace('_', '-')}"
        if not (_is_clean_error(r, command, needle)):
            failures.append(f"{module} {args[-1]}: exit {r.returncode}: {r.stderr[-600:]}")
        NEWER_REFUSALS.append(f"{module}: {needle}")
    assert not failures, "\n".join(failures)
    assert _snapshot(data, value, agent, user, tmp_path / "pointmaze_corrupt") == before, "a refused command changed a file"
    # The user's card of a merged dataset is not replaced either (the card check, on a dataset with a foreign card)
    (data / "README.md").write_text("# my own notes about this dataset\n")
    part = tmp_path / "part"
    shutil.copytree(pointmaze_small, part)
    r = _run("merge_meta", f"--dataset.root={data}", f"--parts=[{part}]")
    assert _is_clean_error(r, "viva-merge-meta", "neither viva-lerobot nor lerobot wrote"), r.stderr[-2000:]
    NEWER_REFUSALS.append("merge_meta: a card of the user's")
    assert (data / "README.md").read_text() == "# my own notes about this dataset\n"


def test_outputs_a_command_wrote_itself_are_replaced_and_listed(tmp_path, reference_run, pointmaze_small, saved_agent):
    """The other side of the rule: a command run again into its own folder replaces its own files (the manifest
    lists them), and viva-progress replaces its own file at the top of the dataset (LeRobot's place for it)."""
    from viva_lerobot.outputs import MANIFEST, read_manifest

    data = tmp_path / "data"
    shutil.copytree(pointmaze_small, data)
    pv = [f"--value.path={reference_run / 'final'}", f"--dataset.root={data}"]
    for _ in range(2):
        assert _run("progress", *pv).returncode == 0
        r = _run("eval_policy", f"--policy.path={saved_agent}", f"--output_dir={tmp_path / 'ev'}")
        assert r.returncode == 0, r.stderr[-2000:]
    assert (data / "viva_progress.parquet").is_file()
    assert read_manifest(tmp_path / "ev") == {"eval_metrics.json": "viva-eval-policy"}
    assert sorted(p.name for p in (tmp_path / "ev").iterdir()) == [MANIFEST, "eval_metrics.json"]


def test_a_saved_config_imports_nothing_and_names_only_registered_choices(tmp_path, saved_agent):
    """A saved agent's config.json is data: a module to import, a module:Env id, a plugin path or a method that is
    not one of viva-rl's is one line, and nothing is imported (Zen of Python not printed, `this` not loaded)."""
    cases = [
        (("env", "import_module"), "this", "run.env.import_module='this'"),
        (("env", "type"), "gym", None),  # with the next one: a gym env whose id imports a module
        (("env", "id"), "this:Nope-v0", "an id of the form module:Env"),
        (("method",), "__import__('os').system('true')", "is not one of"),
        (("env", "type"), "evil", "is not one of"),
        (("dataset", "discover_packages_path"), "this", "names a plugin package"),
    ]
    sys.modules.pop("this", None)
    config = json.loads((saved_agent / "config.json").read_text())
    edited = dict(config, run=json.loads(json.dumps(config["run"])))
    failures = []
    for keys, value, needle in cases:
        node = edited["run"]
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        node[keys[-1]] = value
        if needle is None:
            continue
        folder = tmp_path / f"agent_{len(failures)}_{keys[-1]}"
        shutil.copytree(saved_agent, folder)
        (folder / "config.json").write_text(json.dumps(edited))
        r = _run("eval_policy", f"--policy.path={folder}", "--eval_episodes=1")
        if not _is_clean_error(r, "viva-eval-policy", needle) or "this" in sys.modules:
            failures.append(f"{keys}={value!r}: exit {r.returncode}: {r.stderr[-500:]}")
        NEWER_REFUSALS.append(f"saved config: {needle}")
        edited = dict(config, run=json.loads(json.dumps(config["run"])))  # start the next case from the original
    assert not failures, "\n".join(failures)
    assert "this" not in sys.modules


def test_numbers_are_checked_where_they_enter(tmp_path, reference_run, pointmaze_small, saved_agent):
    """NaN and inf in the reward's settings, in an agent's weights and in a value's config are one line (exit 2)
    before any work; nothing is written."""
    from safetensors.torch import load_file, save_file

    data, final = pointmaze_small, reference_run / "final"
    out = tmp_path / "relabelled"
    rel = [f"--dataset.root={data}", f"--output.root={out}", f"--value.path={final}", "--viva_reward.goal_state=[0,0,0,0]"]
    cases = [("relabel", [*rel, "--viva_reward.beta=nan"], "--viva_reward.beta must be a finite number"),
             ("relabel", [*rel, "--viva_reward.reward_scale=nan"], "--viva_reward.reward_scale must be a finite"),
             ("relabel", [*rel, "--viva_reward.gamma=inf"], "--viva_reward.gamma must be a finite"),
             ("relabel", [*rel, "--viva_reward.gamma=1.5"], "is a discount"),
             ("rl", ["--method=sac", "--beta=nan", f"--output_dir={tmp_path / 'r'}"], "--beta must be a finite")]
    # an agent whose log_std bias is NaN
    nan_agent = tmp_path / "nan_agent"
    shutil.copytree(saved_agent, nan_agent)
    w = load_file(nan_agent / "model.safetensors")
    key = next(k for k in w if k.endswith("log_std.bias"))
    w[key][0] = float("nan")
    save_file(w, nan_agent / "model.safetensors")
    cases.append(("eval_policy", [f"--policy.path={nan_agent}", "--eval_episodes=1"], "hold NaN or inf"))
    # value configs with sizes and numbers that no value has
    for name, field, bad in (("huge", "obs_shape", [10**30]), ("nan_shape", "obs_shape", [float("nan")]),
                             ("abc", "hidden_dims", "abc"), ("inf", "hidden_dims", [float("inf")])):
        v = tmp_path / f"value_{name}"
        shutil.copytree(final, v)
        c = json.loads((v / "config.json").read_text())
        c[field] = bad
        (v / "config.json").write_text(json.dumps(c))
        for module, extra in (("progress", [f"--output_path={tmp_path / f'p_{name}.parquet'}"]),
                              ("report_card", ["--goal.state=[0,0,0,0]", "--success_episodes=[0]",
                                               f"--output_dir={tmp_path / f'card_{name}'}"])):
            cases.append((module, [f"--value.path={v}", f"--dataset.root={data}", *extra], str(v / "config.json")))
    failures = []
    for module, args, needle in cases:
        r = _run(module, *args)
        if not _is_clean_error(r, f"viva-{module.replace('_', '-')}", needle):
            failures.append(f"{module} {args}: exit {r.returncode}: {r.stderr[-600:]}")
        NEWER_REFUSALS.append(f"{module}: {needle}")
    assert not failures, "\n".join(failures)
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(("relabelled", "r", "p_", "card_", ".relab"))
                 and p.name not in ("r",) or p.name == "r" and any(p.iterdir())]
    assert not out.exists() and not [n for n in leftovers if n.startswith(("p_", "card_"))], leftovers


def test_damaged_and_edited_datasets_are_one_line_for_the_newer_commands(tmp_path, reference_run, pointmaze_small):
    """A corrupted data parquet, an info.json with a wrong fps, negative counts or no features: viva-progress,
    viva-report-card and viva-relabel each say so in one line naming the dataset, and write nothing."""
    final = reference_run / "final"
    damaged = {}
    d = tmp_path / "corrupt_parquet"
    shutil.copytree(pointmaze_small, d)
    pq_file = next((d / "data").rglob("*.parquet"))
    pq_file.write_bytes(pq_file.read_bytes()[: pq_file.stat().st_size // 2])
    damaged["corrupt_parquet"] = d
    for name, edit in (("fps", lambda i: i.update(fps=-10)), ("counts", lambda i: i.update(total_episodes=-1)),
                       ("features", lambda i: i.pop("features"))):
        d = tmp_path / name
        shutil.copytree(pointmaze_small, d)
        info = json.loads((d / "meta" / "info.json").read_text())
        edit(info)
        (d / "meta" / "info.json").write_text(json.dumps(info))
        damaged[name] = d
    failures = []
    for name, d in damaged.items():
        for module, args in (("progress", [f"--output_path={tmp_path / f'{name}.parquet'}"]),
                             ("report_card", ["--goal.state=[0,0,0,0]", "--success_episodes=[0]",
                                              f"--output_dir={tmp_path / f'card_{name}'}"]),
                             ("relabel", [f"--output.root={tmp_path / f'rel_{name}'}", "--viva_reward.goal_state=[0,0,0,0]"])):
            r = _run(module, f"--value.path={final}", f"--dataset.root={d}", *args)
            if not _is_clean_error(r, f"viva-{module.replace('_', '-')}", str(d)):
                failures.append(f"{module} on {name}: exit {r.returncode}: {r.stderr[-700:]}")
            NEWER_REFUSALS.append(f"{module}: {name}")
    assert not failures, "\n".join(failures)
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(("card_", "rel_")) or p.suffix == ".parquet"]


def test_relabel_overwrite_replaces_a_dataset_but_never_its_source(tmp_path, reference_run, pointmaze_small):
    final = reference_run / "final"
    args = [f"--value.path={final}", "--viva_reward.goal_state=[0,0,0,0]"]
    out = tmp_path / "rel"
    assert _run("relabel", f"--dataset.root={pointmaze_small}", f"--output.root={out}", *args).returncode == 0
    first = _data_columns(out)["next.reward"]
    r = _run("relabel", f"--dataset.root={pointmaze_small}", f"--output.root={out}", *args, "--viva_reward.beta=2.0")
    assert _is_clean_error(r, "viva-relabel", "already exists")
    NEWER_REFUSALS.append("relabel: an existing output without --overwrite")
    r = _run("relabel", f"--dataset.root={pointmaze_small}", f"--output.root={out}", *args, "--viva_reward.beta=2.0",
             "--overwrite=true")
    assert r.returncode == 0, r.stderr[-2000:]
    assert not np.array_equal(first, _data_columns(out)["next.reward"])  # replaced by the new labels
    source = _snapshot(pointmaze_small)
    r = _run("relabel", f"--dataset.root={out}", f"--output.root={out}", *args, "--overwrite=true")
    assert _is_clean_error(r, "viva-relabel", "neither the source"), r.stderr[-2000:]
    NEWER_REFUSALS.append("relabel: --overwrite over its own source")
    assert _snapshot(pointmaze_small) == source
