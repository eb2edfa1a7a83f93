"""Captions, splits, dataset storage and the `physmodpo data` CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from physmodpo_core.data.captions import make_captions
from physmodpo_core.data.dataset import dataset_info, load_motions, save_motions
from physmodpo_core.data.splits import assign_splits
from physmodpo_core.rotations import axis_angle_to_quat
from physmodpo_core.skeleton import smpl_skeleton
from physmodpo_core.types import Motion, MotionError

from data_helpers import MB_NAMES, SMALL_BVH, synth_bvh

BN1_CONTENT = ["walk", "walk-back", "walk-left", "walk-right", "run", "dash", "bow", "bye", "guide", "byebye",
               "respond", "call", "punch", "kick", "slash", "dance-long", "dance-short"]
BN2_CONTENT = ["walk", "walk-turn-left", "walk-turn-right", "run", "wave-left-hand", "wave-right-hand",
               "wave-both-hands", "raise-up-left-hand", "raise-up-right-hand", "raise-up-both-hands"]
BN1_STYLE = ["normal", "happy", "sad", "angry", "proud", "not-confident", "masculinity", "feminine", "childish",
             "old", "tired", "active", "musical", "giant", "chimpira"]
BN2_STYLE = ["active", "elderly", "exhausted", "feminine", "masculine", "normal", "youthful"]
DM_CONTENT = ["backflip", "cartwheel", "crawl", "dance_a", "dance_b", "getup_facedown", "getup_faceup", "jump",
              "kick", "punch", "roll", "run", "spin", "spinkick", "walk"]


def test_captions_cover_every_label_and_are_deterministic():
    for c in BN1_CONTENT + BN2_CONTENT + DM_CONTENT:
        for s in BN1_STYLE + BN2_STYLE:
            caps = make_captions(c, s, n=3, seed=0, key="k")
            assert len(caps) == 3 and len(set(caps)) == 3
            assert all(isinstance(x, str) and len(x) > 5 for x in caps)
    assert make_captions("wave-right-hand", "old", seed=3, key="a") == make_captions("wave-right-hand", "old",
                                                                                    seed=3, key="a")
    assert "dataset-1_walk" and make_captions("dataset-1_walk", "dataset-1_tired")
    all_caps = {x for k in range(20) for x in make_captions("walk", "old", seed=k)}
    assert any("elderly" in x or "old" in x for x in all_caps)
    with pytest.raises(KeyError):
        make_captions("teleport", "normal")


def test_splits_reproducible_and_stratified():
    names = [f"clip_{c}_{i}" for c in range(6) for i in range(3 + c * 4)]
    contents = [n.split("_")[1] for n in names]
    a = assign_splits(names, contents, seed=7)
    assert a == assign_splits(list(reversed(names)), list(reversed(contents)), seed=7)
    assert a != assign_splits(names, contents, seed=8)
    for c in set(contents):
        got = {a[n] for n, cc in zip(names, contents) if cc == c}
        assert {"train", "test"} <= got
    frac = sum(v == "train" for v in a.values()) / len(a)
    assert 0.7 < frac < 0.9
    assert assign_splits(["solo"], ["x"])["solo"] == "train"


def _motion(name, t, seed):
    rng = np.random.default_rng(seed)
    q = axis_angle_to_quat(rng.normal(0, 0.4, (t, 24, 3)))
    return Motion(smpl_skeleton(), 30.0, rng.normal(0, 1, (t, 3)), q, name=name,
                  meta={"content": "walk", "style": "old", "split": "train" if seed else "test",
                        "captions": ["an elderly person walks"], "fit_error_mean_m": 0.01})


def test_save_load_round_trip(tmp_path):
    ms = [_motion("a", 20, 0), _motion("b", 7, 1)]
    p = tmp_path / "set.npz"
    info = save_motions(p, ms, {"name": "t"})
    assert info["quantization_error_m"] < 1e-3
    back = load_motions(p)
    assert [m.name for m in back] == ["a", "b"]
    for m, b in zip(ms, back):
        assert b.n_frames == m.n_frames and b.fps == 30.0
        assert np.abs(b.positions - m.positions).max() < 1e-3
        assert b.meta["captions"] == ["an elderly person walks"]
    assert [m.name for m in load_motions(p, split="test")] == ["a"]
    d = dataset_info(p)
    assert d["clips"] == 2 and d["frames"] == 27 and d["per_content"] == {"walk": 2}
    assert d["per_split"] == {"test": 1, "train": 1}
    assert not list(tmp_path.glob(".*tmp*"))
    with pytest.raises(MotionError):
        load_motions(tmp_path / "missing.npz")


def test_default_dataset_loads():
    from physmodpo_core.data.dataset import default_dataset_path, load_default

    if not default_dataset_path().exists():
        pytest.skip("embedded dataset not built")
    d = dataset_info(default_dataset_path())
    assert d["clips"] >= 300
    test = load_default("test")
    assert test and all(m.meta["split"] == "test" for m in test)
    assert all(m.fps == 30.0 for m in test)


# ---------------------------------------------------------------- CLI


def _app():
    from physmodpo_cli.data import app

    return app


def test_cli_import_bvh(tmp_path):
    text, _ = synth_bvh(MB_NAMES, n_frames=13, fps=120.0)
    src = tmp_path / "c.bvh"
    src.write_text(text)
    out = tmp_path / "out"
    r = CliRunner().invoke(_app(), ["import", "bvh", str(src), "--skeleton", "cmu", "--out", str(out),
                                    "--iters", "40"])
    assert r.exit_code == 0, r.output
    assert "mean err cm" in r.output
    rep = json.loads((out / "report.json").read_text())
    assert rep["clips"][0]["name"] == "c" and rep["clips"][0]["mean_error_m"] < 0.01
    assert load_motions(out / "motions.npz")[0].n_frames == 4
    r = CliRunner().invoke(_app(), ["info", str(out / "motions.npz"), "--json"])
    assert r.exit_code == 0 and json.loads(r.output)["clips"] == 1


def test_cli_bad_input_exit_2_no_files(tmp_path):
    good = tmp_path / "good.bvh"
    good.write_text(synth_bvh(MB_NAMES, n_frames=5)[0])
    bad = tmp_path / "bad.bvh"
    bad.write_text(SMALL_BVH.replace("Frames: 2", "Frames: 5"))
    out = tmp_path / "out"
    r = CliRunner().invoke(_app(), ["import", "bvh", str(good), str(bad), "--skeleton", "cmu", "--out", str(out)])
    assert r.exit_code == 2
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert lines == [f"error: {bad}: header says 5 frames, the file holds 2"]
    assert not out.exists() or not any(out.iterdir())
    r = CliRunner().invoke(_app(), ["import", "bvh", str(good), "--skeleton", "nosuch", "--out", str(out)])
    assert r.exit_code == 2 and "nosuch" in r.output
    r = CliRunner().invoke(_app(), ["info", str(tmp_path / "none.npz")])
    assert r.exit_code == 2 and r.output.startswith("error: ")


def test_cli_amass(tmp_path):
    p = tmp_path / "a.npz"
    np.savez(p, poses=np.zeros((10, 156)), trans=np.zeros((10, 3)), mocap_framerate=60.0)
    out = tmp_path / "o"
    r = CliRunner().invoke(_app(), ["import", "amass", str(p), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert load_motions(out / "motions.npz")[0].n_frames == 5
