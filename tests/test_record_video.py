"""record_video.py: a GIF from a saved Sawyer run, and clear errors for other folders."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("mujoco", reason="MuJoCo is needed for the Sawyer environment")

slow = pytest.mark.slow  # trains or runs main.py: more than a few seconds

REPO = Path(__file__).resolve().parent.parent


def run(*args, timeout=180):
    return subprocess.run([sys.executable, *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)


def can_render() -> bool:
    code = ("from sawyer_action_discretize import make_sawyer_reach_discrete as make; "
            "env = make(render_mode='rgb_array', width=32, height=32); env.reset(seed=0); "
            "env.render()")
    return run("-c", code).returncode == 0


@pytest.fixture(scope="module")
def sawyer_run(tmp_path_factory):
    log_dir = tmp_path_factory.mktemp("logs")
    result = run("main.py", "--env", "sawyer_reach", "--num_epochs", "1", "--her_type", "final",
                 "--log_dir", str(log_dir))
    assert result.returncode == 0, result.stderr
    return log_dir / "sawyer_reach_final_seed42"


@slow
@pytest.mark.student_code  # trains, so it runs the students' code (tests/conftest.py)
def test_writes_a_gif_of_greedy_episodes(sawyer_run, tmp_path):
    if not can_render():
        pytest.skip("no OpenGL backend for MuJoCo on this machine (MUJOCO_GL="
                    f"{os.environ.get('MUJOCO_GL', 'unset')})")
    from PIL import Image, ImageSequence

    gif = tmp_path / "reach.gif"
    result = run("record_video.py", str(sawyer_run), "--episodes", "1", "--size", "48",
                 "--out", str(gif))
    assert result.returncode == 0, result.stderr
    assert str(gif) in result.stdout
    with Image.open(gif) as image:
        assert image.size == (48, 48)
        durations = [frame.info["duration"] for frame in ImageSequence.Iterator(image)]
    # The reset frame and one per step of a 50-step episode, 20 frames per second (Pillow merges
    # repeated frames into one longer frame, so the total time is what is fixed).
    assert sum(durations) == 51 * 50


def test_folder_without_a_model_exits_2_with_one_line(tmp_path):
    result = run("record_video.py", str(tmp_path))
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "q_network.pt" in result.stderr


@slow
@pytest.mark.student_code  # trains, so it runs the students' code (tests/conftest.py)
def test_bit_flip_run_is_refused_with_one_line(tmp_path):
    trained = run("main.py", "--num_bits", "3", "--num_epochs", "1", "--log_dir", str(tmp_path))
    assert trained.returncode == 0, trained.stderr
    result = run("record_video.py", str(tmp_path / "bit_flip_3bits_no_hindsight_seed42"))
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "sawyer_reach" in result.stderr
