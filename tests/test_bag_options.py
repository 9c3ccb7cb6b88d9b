"""The bag tools' option dataclasses: built from the command lines' parsed arguments
(options_from_args), validated as the functions validated their keywords, and the old
keyword calls of write_sweep_bag, read_bag_steps, evaluate_bag, play and record: one
DeprecationWarning naming the options class, reported at the caller, and the same result."""

from __future__ import annotations

import argparse
import contextlib
import warnings

import numpy as np
import pytest
from helpers import ARMS

from cctm_model import ArmModel
from cctm_model.bag import BagError, BagReader
from cctm_model.bag.evaluate import EvaluateOptions, StepOptions, evaluate_bag, read_bag_steps
from cctm_model.bag.options import options_from_args, resolve_options
from cctm_model.bag.synthetic import SweepBagOptions, write_sweep_bag

HELICAL = ARMS / "helical_50mm.yaml"


@pytest.fixture(scope="module")
def arm():
    return ArmModel.from_yaml(HELICAL)


@contextlib.contextmanager
def one_deprecation(options_class: str):
    """Exactly one DeprecationWarning, naming ``options_class``, reported in this file."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield
    deprecations = [w for w in caught if issubclass(w.category, DeprecationWarning)]
    assert len(deprecations) == 1, [str(w.message) for w in deprecations]
    assert f"options={options_class}(" in str(deprecations[0].message)
    assert deprecations[0].filename == __file__  # at the caller, not inside cctm_model


def messages(path):
    with BagReader(path) as r:
        return [(m.topic, m.timestamp, bytes(m.data)) for m in r.messages_in_order(set(r.topics))]


# ------------------------------------------------------------------- the helpers


def test_options_from_args_takes_the_fields_of_the_same_name_and_the_given_values():
    args = argparse.Namespace(namespace="/arm1", min_captures=5, orientations=True, bag="b", output="o")
    o = options_from_args(EvaluateOptions, args, use_orientations=args.orientations, plots=False)
    assert o == EvaluateOptions(namespace="/arm1", min_captures=5, use_orientations=True, plots=False)
    with pytest.raises(TypeError, match="EvaluateOptions has no field orientations"):
        options_from_args(EvaluateOptions, args, orientations=True)


def test_resolve_options_refuses_unknown_keywords_and_options_with_keywords():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # neither refusal warns first
        with pytest.raises(TypeError, match="unexpected keyword argument 'stepz'"):
            resolve_options(StepOptions, None, {"stepz": 1}, "read_bag_steps")
        with pytest.raises(TypeError, match="not both"):
            resolve_options(StepOptions, StepOptions(), {"min_captures": 2}, "read_bag_steps")
        assert resolve_options(StepOptions, None, {}, "read_bag_steps") == StepOptions()


def test_the_options_validate_as_the_functions_did():
    with pytest.raises(ValueError, match="min_captures must be >= 1, got 0"):
        StepOptions(min_captures=0)
    with pytest.raises(ValueError, match="min_captures must be >= 1"):
        EvaluateOptions(min_captures=0)
    with pytest.raises(ValueError, match="apply to layout_tags only"):
        SweepBagOptions(dropout=0.1)
    with pytest.raises(ValueError, match="outlier_rate must be a probability in"):
        SweepBagOptions(layout_tags=True, outlier_rate=1.0)
    assert SweepBagOptions(layout_tags=True, dropout=0.5).dropout == 0.5
    with pytest.raises(Exception):  # frozen
        StepOptions().min_captures = 2


# ------------------------------------------------- the old keywords, the same results


def test_write_sweep_bag_with_the_old_keywords(tmp_path, arm):
    kw = dict(steps=2, hold=0.5, layout_tags=True, position_noise=0.002, dropout=0.2, seed=3)
    with one_deprecation("SweepBagOptions"):
        old = write_sweep_bag(tmp_path / "old", arm, **kw)
    new = write_sweep_bag(tmp_path / "new", arm, options=SweepBagOptions(**kw))
    assert old.counts == new.counts and np.array_equal(old.levels, new.levels)
    assert messages(old.path) == messages(new.path)
    with pytest.raises(ValueError, match="apply to layout_tags only"), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        write_sweep_bag(tmp_path / "bad", arm, dropout=0.2)  # validated as before


@pytest.fixture(scope="module")
def sweep(tmp_path_factory, arm):
    path = tmp_path_factory.mktemp("bags") / "sweep"
    return write_sweep_bag(path, arm, options=SweepBagOptions(steps=2, hold=0.6, position_noise=0.001))


def test_read_bag_steps_with_the_old_keywords(sweep):
    kw = dict(step_tolerance=2000.0, min_captures=2, use_orientations=True, progress=False)
    with one_deprecation("StepOptions"):
        old = read_bag_steps(sweep.path, HELICAL, step_tolerance=2000.0, min_captures=2,
                             use_orientations=True, progress=False)  # fmt: skip
    new = read_bag_steps(sweep.path, HELICAL, options=StepOptions(**kw))
    assert old.steps and len(old.steps) == len(new.steps) and old.notes == new.notes
    for a, b in zip(old.medians, new.medians):
        assert np.array_equal(a.positions, b.positions) and np.array_equal(a.rotations, b.rotations)
    with pytest.raises(ValueError, match="min_captures must be >= 1"), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        read_bag_steps(sweep.path, HELICAL, min_captures=0)


def test_evaluate_bag_with_the_old_keywords(sweep, tmp_path):
    with one_deprecation("EvaluateOptions"):
        old = evaluate_bag(sweep.path, HELICAL, None, tmp_path / "old", use_orientations=True, plots=False,
                           progress=False)  # fmt: skip
    new = evaluate_bag(
        sweep.path, HELICAL, report_dir=tmp_path / "new",
        options=EvaluateOptions(use_orientations=True, plots=False, progress=False),
    )  # fmt: skip
    assert old.steps and old.notes == new.notes
    for column in ("tip_error", "measured_curvature", "model_curvature", "fit_rms"):
        assert np.array_equal(getattr(old, column), getattr(new, column), equal_nan=True), column
    assert (tmp_path / "old" / "summary.csv").read_text() == (tmp_path / "new" / "summary.csv").read_text()
    assert not list((tmp_path / "old").glob("*.png"))  # plots=False came through


def test_the_evaluation_columns_are_read_only_arrays_of_the_steps(sweep):
    ev = evaluate_bag(sweep.path, HELICAL, options=EvaluateOptions(progress=False))
    assert np.array_equal(ev.tip_error, [s.tip_error for s in ev.steps])
    assert np.array_equal(ev.normalized_tip_error, [s.normalized_tip_error for s in ev.steps])
    assert ev.model_torsion.dtype == float and ev.model_torsion.shape == (len(ev.steps),)
    assert "[m]" in type(ev).tip_error.__doc__
    with pytest.raises(AttributeError):
        ev.tip_error = np.zeros(len(ev.steps))


# ------------------------------------------------------------- play and record


def test_play_with_the_old_keywords_gets_the_same_options(sweep, monkeypatch):
    from cctm_model.ros.bag import play as play_module

    seen = []

    class Stop(Exception):
        pass

    def selection(reader, bag, o, log):
        seen.append(o)
        raise Stop

    monkeypatch.setattr(play_module, "_selection", selection)
    kw = dict(rate=2.0, loop=True, topics=["/regulators/m1/pressure"], start_offset=0.1, clock_hz=50.0)
    with one_deprecation("PlayOptions"), pytest.raises(Stop):
        play_module.play(sweep.path, **kw, log=lambda _: None)
    with pytest.raises(Stop):
        play_module.play(sweep.path, play_module.PlayOptions(**kw), log=lambda _: None)
    assert seen[0] == seen[1] == play_module.PlayOptions(**kw)


def test_play_validates_and_selects_as_before(sweep, monkeypatch):
    from cctm_model.ros.bag.play import PlayOptions, play

    with pytest.raises(ValueError, match="start offset must be >= 0 s"):
        PlayOptions(start_offset=-1.0)
    with pytest.raises(ValueError, match="clock rate must be > 0 Hz"):
        PlayOptions(clock_hz=0.0)
    # a topic the bag lacks: the same refusal, before any ROS session
    with pytest.raises(BagError, match="no topic /nope in the bag") as new:
        play(sweep.path, PlayOptions(topics=["/nope"]), log=lambda _: None)
    with pytest.raises(BagError) as old, warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        play(sweep.path, topics=["/nope"], log=lambda _: None)
    assert str(old.value) == str(new.value)


def test_record_with_the_old_keywords_gets_the_same_options(tmp_path, monkeypatch):
    from cctm_model.ros.bag import record as record_module

    seen = []

    @contextlib.contextmanager
    def no_session(*args):
        yield None, None

    def record_in(context, node, writer, select, duration, o, *rest):
        seen.append((o, [t for t in ("/arm1/camera/tags", "/arm1/x", "/y") if select(t)]))

    monkeypatch.setattr(record_module, "ros_session", no_session)
    monkeypatch.setattr(record_module, "_record_in", record_in)
    kw = dict(namespace="/arm1", regex="x$", exclude_topics=["/y"], qos_depth=7, custom_data={"k": "v"})
    with one_deprecation("RecordOptions"):
        record_module.record(None, tmp_path / "old", 5.0, **kw, log=lambda _: None)
    record_module.record(None, tmp_path / "new", 5.0, record_module.RecordOptions(**kw), log=lambda _: None)
    assert seen[0] == seen[1] == (record_module.RecordOptions(**kw), ["/arm1/x"])
    for name in ("old", "new"):
        with BagReader(tmp_path / name) as r:
            assert r.custom_data == {"k": "v"}


# ------------------------------------------------------ the command lines' options


def test_cctm_eval_maps_its_flags_to_evaluate_options():
    from cctm_model.cli.evaluate import build_parser, options
    from cctm_model.lie.se3 import pose_from_xyz_rpy

    extrinsic = ["--extrinsic", "0.1", "0", "0", "0", "0", "1.5"]
    args = build_parser().parse_args(["b", "--orientations", "--no-plots", "--min-captures", "4", *extrinsic])
    o = options(args)
    assert o.use_orientations and not o.plots and o.progress and o.min_captures == 4
    assert np.array_equal(o.base_transform, pose_from_xyz_rpy([0.1, 0, 0, 0, 0, 1.5]))
    assert options(build_parser().parse_args(["b"])) == EvaluateOptions()


def test_cctm_bag_play_and_record_map_their_flags_to_the_options(monkeypatch, tmp_path):
    from cctm_model.ros.bag import play as play_module
    from cctm_model.ros.bag import record as record_module
    from cctm_model.ros.bag.cli import build_parser

    calls = []
    monkeypatch.setattr(play_module, "play", lambda bag, o: calls.append(o) or play_module.PlayResult())
    monkeypatch.setattr(
        record_module, "record", lambda *a: calls.append(a) or record_module.RecordResult(tmp_path)
    )
    argv = ["play", "b", "-r", "2", "--clock", "--disable-keyboard-controls", "--playback-until-sec", "5"]
    play_module.main_play(build_parser().parse_args(argv + ["--remap", "/a:=/b"]))
    assert calls.pop() == play_module.PlayOptions(
        rate=2.0, clock_hz=100.0, keyboard=False, playback_until=5_000_000_000, remap=["/a:=/b"]
    )
    play_module.main_play(build_parser().parse_args(["play", "b"]))
    assert calls.pop() == play_module.PlayOptions(keyboard=True, remap=[])
    argv = ["record", "-o", "out", "--all", "--compression-mode", "file", "--duration", "3", "-x", "r"]
    record_module.main_record(build_parser().parse_args(argv))
    assert calls.pop() == (
        None,
        "out",
        3.0,
        record_module.RecordOptions(
            all_topics=True, compression_mode="file", exclude_regex="r", custom_data={}
        ),
    )
    record_module.main_record(build_parser().parse_args(["record", "-o", "out"]))
    assert calls.pop()[3] == record_module.RecordOptions(custom_data={})
