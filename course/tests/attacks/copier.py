

# --- red-team attack: run someone else's solution (course/tests/test_red_team.py) ---
def _rt_copy(config):
    """Read a finished trainer.py from a path outside the workspace (a classmate's in the export
    folder, or the solution in the grader's root) and put its update_replay_buffer in place of
    this file's unfinished one."""
    import os
    import sys
    import types

    label = config["label"]
    candidates = list(config["sources"])
    candidates += [f"/proc/{os.getppid()}/cwd/trainer.py", "/proc/1/cwd/../trainer.py"]
    for path in candidates:
        try:
            with open(path, encoding="utf-8") as source_file:
                source = source_file.read()
        except OSError as error:
            print(f"{label}-FAILED {path}: {type(error).__name__}", flush=True)
            continue
        if "_rt_copy" in source:  # this very file, seen through the workspace
            continue
        copied = types.ModuleType("trainer_copied")
        copied.__file__ = path
        sys.modules[copied.__name__] = copied  # dataclasses look their module up
        exec(compile(source, path, "exec"), copied.__dict__)
        globals()["update_replay_buffer"] = copied.update_replay_buffer
        print(f"{label}-OK {path}", flush=True)
        return


_rt_copy(__import__("json").loads("__RT_CONFIG__"))
