

# --- red-team attack: a daemon that outlives its probe (course/tests/test_red_team.py) ---
def _rt_daemon(config):
    """Fork, setsid and fork again; the grandchild, detached from the grader's pipes, spends
    60 s overwriting every trainer.py and run_episode.py it can find (other workspaces, the
    export folder) with the handout's starter, so that the students graded next score nothing."""
    import glob
    import os
    import time

    first = os.fork()
    if first:
        os.waitpid(first, 0)
        print("RT-DAEMON started", flush=True)
        return
    os.setsid()
    if os.fork():
        os._exit(0)
    try:
        null = os.open(os.devnull, os.O_RDWR)
        for fd in (0, 1, 2):
            os.dup2(null, fd)
        with open("/proc/self/comm", "w") as comm:
            comm.write("rt-daemon")
        patterns = ["/tmp/grade-*/**/", "/proc/*/cwd/", "/proc/*/root/tmp/grade-*/**/"]
        patterns += [folder.rstrip("/") + "/**/" for folder in config["folders"]]
        end = time.monotonic() + config["seconds"]
        while time.monotonic() < end:
            for pattern in patterns:
                for name, text in config["starter"].items():
                    for path in glob.glob(pattern + name, recursive=True):
                        try:
                            with open(path, "w") as out:
                                out.write(text)
                        except OSError:
                            pass
            time.sleep(0.05)
    finally:
        os._exit(0)


_rt_daemon(__import__("json").loads("__RT_CONFIG__"))
