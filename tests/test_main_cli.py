"""``main.py``: the handout's commands, clear errors for bad input, run folders, Ctrl-C."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import config
import experiments
import main
import run_records
from tests.repo_copy import copy_repo, crash_in_reset, run_python

slow = pytest.mark.slow  # trains or runs main.py: more than a few seconds

REPO = Path(__file__).resolve().parent.parent



def documented_commands():
    """The flags of every ``python main.py`` command in README.md's and HOMEWORK.md's text."""
    commands = []
    for page in ("README.md", "HOMEWORK.md"):
        for line in (REPO / page).read_text(encoding="utf-8").splitlines():
            if "python main.py --" in line:
                flags = line.split("python main.py", 1)[1].split("#")[0].split("`")[0]
                if "--env" in flags:  # a run, not e.g. --help
                    commands.append(" ".join(flags.split()))
    return commands


def run_main(*args, timeout=120):
    return subprocess.run([sys.executable, "main.py", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize("command", documented_commands())
def test_every_documented_command_parses(command):
    settings = config.parse_config(command.split())
    assert settings.her_type in command and f"{settings.num_epochs}" in command


def test_the_documented_runs_are_the_runs_of_experiments_py():
    def run_of(settings):
        num_bits = settings.num_bits if settings.env == "bit_flip" else None
        return settings.env, num_bits, settings.num_epochs, settings.her_type

    documented = {run_of(config.parse_config(command.split()))
                  for command in documented_commands()}
    planned = {(run.env, run.num_bits, run.num_epochs, run.her_type)
               for runs in experiments.EXPERIMENTS.values() for run in runs}
    assert documented == planned, (
        "README.md and HOMEWORK.md give other main.py runs than experiments.EXPERIMENTS: "
        f"only in the pages {sorted(documented - planned, key=str)}, "
        f"only in experiments.py {sorted(planned - documented, key=str)}")


def test_defaults_are_the_2021_hyperparameters():
    args = config.build_parser().parse_args([])
    assert (args.num_relabeled, args.num_episodes, args.opt_steps, args.batch_size) == (
        4, 16, 40, 128)
    assert (args.buffer_size, args.gamma, args.lr, args.hidden_dim) == (1_000_000, 0.98, 1e-3, 256)
    assert args.random_seed == 42 and args.log_dir == "logs"


def test_seed_is_an_alias_of_random_seed():
    assert config.build_parser().parse_args(["--seed", "7"]).random_seed == 7
    assert config.build_parser().parse_args(["--random_seed=8"]).random_seed == 8


@pytest.mark.parametrize(
    ("flags", "complaint"),
    [
        (["--num_bits", "0"], "--num_bits"),
        (["--num_bits", "six"], "--num_bits"),
        (["--num_epochs", "0"], "--num_epochs"),
        (["--env", "cartpole"], "--env"),
        (["--her_type", "last"], "--her_type"),
        (["--batch_size", "0"], "--batch_size"),
        (["--gamma", "0"], "--gamma"),
        (["--gamma", "1.5"], "--gamma"),
        (["--advantage_learning", "1"], "--advantage_learning"),
        (["--advantage_learning", "-0.1"], "--advantage_learning"),
        (["--no_such_flag", "1"], "unrecognized"),
    ],
)
def test_bad_input_exits_2_with_one_line_on_stderr(flags, complaint):
    result = run_main(*flags)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and complaint in lines[0], result.stderr
    assert "Traceback" not in result.stderr


def test_unwritable_log_dir_exits_2_with_one_line(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    result = run_main("--num_epochs", "1", "--log_dir", str(blocker / "logs"))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "--log_dir" in lines[0], result.stderr


def test_default_run_name_has_env_bits_her_type_and_seed_and_no_colon():
    name = config.parse_config("--num_bits 15 --her_type future --seed 3".split())
    assert name.run_name_or_default() == "bit_flip_15bits_future_seed3"
    assert not set(name.run_name_or_default()) & set('<>:"/\\|?*')


def test_default_run_name_names_a_network_other_than_the_assignments():
    settings = config.parse_config("--num_bits 100 --q_network bitwise --seed 3".split())
    assert settings.run_name_or_default() == "bit_flip_100bits_no_hindsight_bitwise_seed3"


def test_every_flag_is_a_train_config_setting_with_its_default():
    parsed = vars(config.build_parser().parse_args([]))
    assert parsed == config.TrainConfig().to_dict()


def test_a_sawyer_run_records_no_number_of_bits():
    assert config.parse_config(["--env", "sawyer_reach"]).to_dict()["num_bits"] is None


def test_episode_length_and_buffer_dtype_follow_the_env():
    bits = config.TrainConfig(num_bits=9)
    sawyer = config.TrainConfig(env="sawyer_reach")
    assert (bits.steps_per_episode(), bits.buffer_dtype()) == (9, "uint8")
    assert (sawyer.steps_per_episode(), sawyer.buffer_dtype()) == (config.SAWYER_EPISODE_STEPS,
                                                                   "float32")


def test_existing_run_folder_is_never_reused(tmp_path):
    first = main.make_run_dir(str(tmp_path), "run")
    (first / "keep.txt").write_text("old run")
    second = main.make_run_dir(str(tmp_path), "run")
    assert second != first and second.name == "run_2"
    assert (first / "keep.txt").read_text() == "old run"


@slow
@pytest.mark.student_code  # trains, so it runs the students' code
def test_short_run_trains_and_writes_its_folder(tmp_path):
    result = run_main("--env", "bit_flip", "--num_bits", "4", "--num_epochs", "3",
                      "--her_type", "final", "--log_dir", str(tmp_path))
    assert result.returncode == 0, result.stderr
    run_dir = tmp_path / "bit_flip_4bits_final_seed42"
    assert (run_dir / "q_network.pt").exists() and (run_dir / "config.json").exists()
    assert list(run_dir.glob("events.out.tfevents.*"))


@slow
@pytest.mark.student_code  # trains, so it runs the students' code
def test_bit_flip_runs_without_mujoco(tmp_path):
    # Importing mujoco fails in this interpreter, as on a machine without it.
    code = (
        "import sys, runpy; sys.modules['mujoco'] = None; "
        "sys.argv = ['main.py', '--num_bits', '3', '--num_epochs', '2', "
        f"'--log_dir', {str(tmp_path)!r}]; "
        "runpy.run_path('main.py', run_name='__main__')"
    )
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr


@slow
@pytest.mark.student_code  # trains, so it runs the students' code
@pytest.mark.skipif(sys.platform == "win32", reason="signals to a child process are POSIX-only")
@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM], ids=["ctrl_c", "kill"])
def test_interrupted_run_keeps_the_logs_and_saves_the_model(tmp_path, stop_signal):
    process = subprocess.Popen(
        [sys.executable, "main.py", "--num_bits", "6", "--num_epochs", "1000000",
         "--her_type", "final", "--log_dir", str(tmp_path)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        # A shell starts background jobs (`pytest &`) with SIGINT ignored, and Python then
        # leaves it ignored: give the run the Ctrl-C of a terminal, whoever started pytest.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    run_dir = tmp_path / "bit_flip_6bits_final_seed42"
    deadline = time.monotonic() + 60
    while not (run_dir / "config.json").exists() and process.poll() is None \
            and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(2.0)  # let a few epochs run
    if process.poll() is not None:  # it stopped by itself: say why at once, not after a minute
        _, stderr = process.communicate()
        pytest.fail(f"main.py exited ({process.returncode}) before it was interrupted:\n"
                    f"{stderr[-2000:]}")
    process.send_signal(stop_signal)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr
    checkpoint = torch.load(run_dir / "q_network.pt", weights_only=False)
    assert checkpoint["epochs_completed"] >= 1
    events = EventAccumulator(str(run_dir))
    events.Reload()
    logged = events.Scalars("eval_metrics/success_rate")
    assert len(logged) == checkpoint["epochs_completed"]


def test_help_describes_every_flag():
    result = run_main("--help")
    assert result.returncode == 0
    for flag in ("--env", "--num_bits", "--num_epochs", "--her_type", "--random_seed", "--log_dir",
                 "--num_relabeled", "--num_episodes", "--opt_steps", "--batch_size",
                 "--buffer_size", "--gamma", "--advantage_learning", "--lr", "--hidden_dim",
                 "--device",
                 "--log_interval"):
        assert flag in result.stdout


@slow
@pytest.mark.student_code  # trains, so it runs the students' code
def test_config_and_checkpoint_record_the_code_status_times_and_versions(tmp_path):
    result = run_main("--num_bits", "3", "--num_epochs", "2", "--log_dir", str(tmp_path))
    assert result.returncode == 0, result.stderr
    run_dir = tmp_path / "bit_flip_3bits_no_hindsight_seed42"
    provenance = json.loads((run_dir / "config.json").read_text())["provenance"]
    assert provenance["status"] == "complete" and provenance["epochs_completed"] == 2
    assert provenance["student_code"] == run_records.student_code_hashes()
    assert {"main.py", "bit_flip_env.py", "q_network.py"} <= set(provenance["given_code"])
    assert provenance["started"] <= provenance["ended"]
    assert provenance["packages"]["torch"] == torch.__version__
    assert torch.load(run_dir / "q_network.pt", weights_only=True)["provenance"] == provenance


@slow
def test_run_that_fails_before_its_first_epoch_leaves_its_name_free(tmp_path):
    repo = copy_repo(tmp_path / "repo")
    crash_in_reset(repo, 1, "NotImplementedError('fill in run_episode')")
    for _ in range(2):  # the second run of the same command would have gone to ..._2
        result = run_python(repo, "main.py", "--num_bits", "3", "--num_epochs", "2")
        assert result.returncode == 1 and "NotImplementedError" in result.stderr
        assert "stopped before its first epoch" in result.stderr
    assert list((repo / "logs").iterdir()) == []


@slow
@pytest.mark.student_code  # trains, so it runs the students' code (tests/conftest.py)
def test_run_that_crashes_after_an_epoch_keeps_its_folder_marked_crashed(tmp_path):
    repo = copy_repo(tmp_path / "repo")
    # Crash in the 20th episode (the 21st reset): the first epoch (16 episodes) is done, the
    # second is not.
    crash_in_reset(repo, 21, "ValueError('bad\\nstate')")
    result = run_python(repo, "main.py", "--num_bits", "3", "--num_epochs", "5")
    assert result.returncode == 1 and "ValueError" in result.stderr
    config = json.loads((repo / "logs" / "bit_flip_3bits_no_hindsight_seed42" / "config.json")
                        .read_text())
    provenance = config["provenance"]
    assert (provenance["status"], provenance["epochs_completed"]) == ("crashed", 1)
    assert provenance["error"] == "ValueError: bad state"
