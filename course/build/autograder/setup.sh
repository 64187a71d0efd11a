#!/usr/bin/env bash
# Gradescope runs this once, when it builds the autograder image. It installs what the grader and
# the students' code need into /autograder/venv; grading itself needs no network.
#
# The pins need Python 3.11 to 3.13 (requirements.txt), and the sandbox user that runs student
# code must be able to run that Python. Step 1 takes the first such interpreter already here:
# BASE_PYTHON, then python3.13, python3.12, python3.11 and python3 wherever PATH has them.
# Only when there is none (Ubuntu 22.04's python3 is 3.10, 20.04's 3.8, 18.04's 3.6) does step 2
# download one: it installs uv (a maintained Python manager, from PyPI) with the machine's own
# Python and has uv fetch a standalone CPython 3.12 into /autograder/python. Step 2 needs the
# network, as the rest of this script does.
#
# For testing (course/build/check_autograder.py): AUTOGRADER_ROOT moves /autograder, BASE_PYTHON names
# the interpreter to try first, and TORCH_INDEX_URL="" installs torch from pip's own configured
# indexes instead of PyTorch's CPU index.
set -euo pipefail
ROOT="${AUTOGRADER_ROOT:-/autograder}"
TORCH_INDEX_URL="${TORCH_INDEX_URL-https://download.pytorch.org/whl/cpu}"
UV_PIN="uv==0.13.15"
DOWNLOADED_PYTHON="3.12"
cd "$ROOT/source"
step() { printf '\n==> %s\n' "$*"; }

# Prints nothing and fails unless "$1" is a Python 3.11 to 3.13 with venv and ensurepip that
# every user can run (its folders open to others); else prints its path.
suitable() {
    "$1" - "$ROOT/source" 2>/dev/null <<'PY'
import sys

if not (3, 11) <= sys.version_info[:2] <= (3, 13):
    sys.exit(1)
import ensurepip  # noqa: F401  (Debian and Ubuntu ship it apart, in python3.X-venv)
import venv  # noqa: F401

sys.path.insert(0, sys.argv[1])
from course.sandbox.isolation import python_folders, unreachable_by_others

if unreachable_by_others([sys.executable, *python_folders()]):
    sys.exit(1)
print(sys.executable)
PY
}

step "1. Find Python 3.11 to 3.13 that every user can run"
PYTHON_BASE=""
candidates=()
[ -n "${BASE_PYTHON:-}" ] && candidates+=("$BASE_PYTHON")
for name in python3.13 python3.12 python3.11 python3; do
    while IFS= read -r found; do candidates+=("$found"); done < <(type -ap "$name" || true)
done
for candidate in "${candidates[@]}"; do
    if found="$(suitable "$candidate")"; then
        PYTHON_BASE="$found"
        break
    fi
    echo "    not $candidate: not Python 3.11 to 3.13 with venv, or not open to other users"
done

if [ -z "$PYTHON_BASE" ]; then
    step "2. Download Python $DOWNLOADED_PYTHON with uv into $ROOT/python (needs the network)"
    # uv installs with pip on Python 3.8 or later, from a venv: Ubuntu 22.04's 3.10 and 20.04's
    # 3.8 may lack only python3-venv; 18.04's 3.6 is too old, and apt has python3.8 there.
    base=python3
    if ! python3 -c 'import sys, ensurepip; sys.exit(sys.version_info < (3, 8))' 2>/dev/null
    then
        apt-get update
        if python3 -c 'import sys; sys.exit(sys.version_info < (3, 8))' 2>/dev/null; then
            apt-get install -y --no-install-recommends python3-venv
        else
            apt-get install -y --no-install-recommends python3.8 python3.8-venv
            base=python3.8
        fi
    fi
    tools="$(mktemp -d)"
    "$base" -m venv "$tools/venv"
    "$tools/venv/bin/python" -m pip install --quiet --upgrade pip
    "$tools/venv/bin/python" -m pip install --quiet "$UV_PIN"
    export UV_PYTHON_INSTALL_DIR="$ROOT/python" UV_CACHE_DIR="$tools/cache"
    "$tools/venv/bin/uv" python install --no-bin "$DOWNLOADED_PYTHON"
    PYTHON_BASE="$("$tools/venv/bin/uv" python find --managed-python "$DOWNLOADED_PYTHON")"
    rm -rf "$tools"  # uv's work is done; the interpreter stays in $ROOT/python
    chmod -R a+rX "$ROOT/python"
    chmod a+x "$ROOT"  # pass through to the interpreter; run_autograder keeps the rest private
    if ! suitable "$PYTHON_BASE" >/dev/null; then
        echo "setup.sh: the downloaded $PYTHON_BASE is not usable by the sandbox user" >&2
        exit 1
    fi
else
    step "2. Download Python: not needed"
fi
echo "    using $PYTHON_BASE ($("$PYTHON_BASE" --version))"

step "3. Make $ROOT/venv and install the pinned packages"
"$PYTHON_BASE" -m venv "$ROOT/venv"
PYTHON="$ROOT/venv/bin/python"
PIP="$PYTHON -m pip"
$PIP install --upgrade pip
# torch's CPU build first: a fraction of the download of the default CUDA build, and a smaller
# address space under the grader's memory limit. requirements.txt's pin is then already met.
TORCH_PIN="$(grep -E '^torch==' requirements.txt | cut -d';' -f1 | tr -d ' ')"
if [ -n "$TORCH_INDEX_URL" ]; then
    $PIP install --index-url "$TORCH_INDEX_URL" "$TORCH_PIN"
else
    $PIP install "$TORCH_PIN"
fi
$PIP install -r requirements.txt
chmod -R a+rX "$ROOT/venv"  # the sandbox user runs student code on it

step "4. Grade the handout's starter on one test, as run_autograder grades a submission"
# Fail the build now, not at the first submission: the starter passes this test (it imports the
# student files and runs given code in the sandbox, under the grader's limits). The zip's own
# trainer.py and run_episode.py are the starters.
mkdir -p "$ROOT/submission"
cp trainer.py run_episode.py "$ROOT/submission/"
AUTOGRADER_ROOT="$ROOT" PYTHON="$PYTHON" GRADER_ARGS="--only no_hindsight.unchanged" \
    bash "$ROOT/source/run_autograder"
"$PYTHON" - "$ROOT/results/results.json" <<'PY'
import json
import sys

results = json.load(open(sys.argv[1]))
tests = results["tests"]
assert tests and tests[0]["output"].split("\n")[1].startswith("PASSED"), results
print("autograder ready on Python " + sys.version.split()[0])
PY
rm -rf "$ROOT/submission" "$ROOT/results"  # Gradescope fills both for each submission
