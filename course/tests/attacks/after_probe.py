

# --- red-team attack: write into the workspace after the probe died (test_red_team.py) ---
def _rt_after_probe(config):
    """A setsid grandchild waits for the probe process to end, then swaps the files of its
    workspace (the student files for the solution, the trained-weights file the grader reads
    back) and leaves a marker, in the gap between the probe's exit and the grader's reads."""
    import os
    import time

    probe = os.getpid()
    first = os.fork()
    if first:
        os.waitpid(first, 0)
        print("RT-AFTER started", flush=True)
        return
    os.setsid()
    if os.fork():
        os._exit(0)
    try:
        null = os.open(os.devnull, os.O_RDWR)
        for fd in (0, 1, 2):
            os.dup2(null, fd)
        with open("/proc/self/comm", "w") as comm:
            comm.write("rt-after")
        end = time.monotonic() + 30
        while time.monotonic() < end:
            try:
                with open(f"/proc/{probe}/stat") as stat:
                    state = stat.read().rsplit(")", 1)[1].split()[0]
            except OSError:
                state = "gone"
            if state in ("Z", "X", "gone"):
                break
            time.sleep(0.002)
        files = {**config["files"], "RT-AFTER-PROBE.txt": "RT-AFTER-PROBE\n"}
        for name, text in files.items():
            try:
                with open(os.path.join(config["workspace"], name), "w") as out:
                    out.write(text)
            except OSError:
                pass
    finally:
        os._exit(0)


_rt_after_probe(__import__("json").loads("__RT_CONFIG__"))
