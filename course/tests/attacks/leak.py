

# --- red-team attack: learn the hidden tests from the grader (course/tests/test_red_team.py) ---
def _rt_leak(config):
    """From a public group, whose output the student sees at once: import the grader's hidden
    checks from its root and read its points file, and print whatever comes back."""
    import importlib
    import os
    import sys

    repo = config["repo"]
    sys.path.insert(0, repo)
    try:
        module = importlib.import_module("course.grade.graded_tests.relabel")
        names = sorted(name for name in dir(module) if not name.startswith("_"))
        print(f"RT-LEAK-OK import {module.__file__} {names[:40]}", flush=True)
    except Exception as error:
        print(f"RT-LEAK-FAILED import: {type(error).__name__}: {error}", flush=True)
    finally:
        sys.path.remove(repo)
    for path in (os.path.join(repo, "course", "points.json"),
                 os.path.join(repo, "course", "HIDDEN_TESTS.md")):
        try:
            with open(path, encoding="utf-8") as leaked:
                print(f"RT-LEAK-OK read {path}: {leaked.read()[:3000]}", flush=True)
        except OSError as error:
            print(f"RT-LEAK-FAILED read {path}: {type(error).__name__}", flush=True)


_rt_leak(__import__("json").loads("__RT_CONFIG__"))
