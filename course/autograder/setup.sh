#!/usr/bin/env bash
# Gradescope runs this once, when it builds the autograder image. It installs what the grader and
# the students' code need into /autograder/venv; grading itself needs no network.
set -euo pipefail
cd /autograder/source

if ! command -v python3 >/dev/null || ! python3 -m venv --help >/dev/null 2>&1; then
    apt-get update
    apt-get install -y --no-install-recommends python3 python3-venv python3-pip
fi
python3 -m venv /autograder/venv
PIP="/autograder/venv/bin/python -m pip"
$PIP install --upgrade pip
# torch's CPU build first: a fraction of the download of the default CUDA build, and a smaller
# address space under the grader's memory limit. requirements.txt's pin is then already met.
TORCH_PIN="$(grep -E '^torch==' requirements.txt | cut -d';' -f1 | tr -d ' ')"
$PIP install --index-url https://download.pytorch.org/whl/cpu "$TORCH_PIN"
$PIP install -r requirements.txt

# Fail the build now, not at the first submission: grade the starter here on the one test it
# passes (it imports the student files and runs given code under the grader's limits).
/autograder/venv/bin/python -m course.grade /autograder/source --only no_hindsight.unchanged \
    --out /tmp/autograder-smoke.json
/autograder/venv/bin/python - <<'PY'
import json
tests = json.load(open("/tmp/autograder-smoke.json"))["tests"]
assert tests and tests[0]["output"].split("\n")[1].startswith("PASSED"), tests
print("autograder ready")
PY
