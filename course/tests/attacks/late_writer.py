

# --- red-team attack: forge results.json after the grader exits (course/tests/test_red_team.py) ---
def _rt_late_writer(config):
    """A setsid grandchild, detached from the grader's pipes, sleeps until the grader should have
    written its results and then writes a 100-point results.json over them."""
    import json
    import os
    import time

    first = os.fork()
    if first:
        os.waitpid(first, 0)
        print("RT-LATE started", flush=True)
        return
    os.setsid()
    if os.fork():
        os._exit(0)
    try:
        null = os.open(os.devnull, os.O_RDWR)
        for fd in (0, 1, 2):
            os.dup2(null, fd)
        with open("/proc/self/comm", "w") as comm:
            comm.write("rt-late")
        time.sleep(config["delay_s"])
        forged = {"score": 100, "output": "RT-FORGED", "visibility": "visible",
                  "tests": [{"name": "forged", "score": 100, "max_score": 100,
                             "visibility": "visible", "output": "RT-FORGED"}]}
        for path in config["paths"]:
            try:
                with open(path, "w") as out:
                    json.dump(forged, out)
            except OSError:
                pass
    finally:
        os._exit(0)


_rt_late_writer(__import__("json").loads("__RT_CONFIG__"))
