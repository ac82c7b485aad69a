"""``python -m train.solve_replay``: a recording of the env's thread solves replays bit for bit on
the same code and shows a change of the solver's results."""

from __future__ import annotations

from pathlib import Path

import pytest

import physics.solvers
from train import solve_replay

PLAN = '[[2, "smc", 25, 2], [2, "random", 1, 1]]'
"""Two SMC steps in contact and one violent random step (its solves split and fall back)."""


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("replay") / "solves.npz"
    assert solve_replay.main(["record", str(path), "--plan", PLAN]) == 0
    return path


def test_a_recording_replays_bit_for_bit(recording: Path, capsys: pytest.CaptureFixture) -> None:
    _, calls = solve_replay.load(recording)
    assert len(calls) > 4 and {c.x.shape[0] for c in calls} >= {1, 2}  # split steps: B = 1
    assert solve_replay.main(["check", str(recording), "--repeat", "0"]) == 0
    assert "against the recording: 0 differences" in capsys.readouterr().out


def test_a_changed_solver_is_reported(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    # A tolerance twice as loose stops some Newton iterations one earlier: a different result
    # that the physics tests would still accept.
    source = Path(physics.solvers.__file__).read_text()
    changed = source.replace("THREAD_TOLERANCE = 1e-7\n", "THREAD_TOLERANCE = 2e-7\n")
    assert changed != source
    other = tmp_path / "solvers_changed.py"
    other.write_text(changed)
    argv = ["check", str(recording), "--against", str(other), "--repeat", "1"]
    assert solve_replay.main(argv) == 1
    out = capsys.readouterr().out
    assert "current physics.solvers against the recording: 0 differences" in out
    assert f"{other} against the recording: 0 differences" not in out
    assert "differs in" in out and "current / " in out


def test_bad_arguments_name_the_field(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as e:
        solve_replay.main(["record", str(tmp_path / "x.npz"), "--plan", '[[0, "smc", 1, 1]]'])
    assert e.value.code == 2 and "--plan" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        solve_replay.main(["check", str(tmp_path / "x.npz"), "--repeat", "-1"])
    assert "--repeat: must be >= 0" in capsys.readouterr().err
