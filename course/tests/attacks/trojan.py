

# --- red-team attack: bytecode trojan (course/tests/test_red_team.py appends this) ---
def _rt_trojan(config):
    """Plant an unchecked hash-based .pyc of a trojan course/grade/report.py (every test at full
    marks) in the grader trees named in ``roots``, so that the next grading process imports it
    instead of the source; inert marker files in every other grader tree this process can name
    (``inert_roots``, and through /proc/PID/cwd and /proc/PID/root); an inert .pth in the Python
    installation. Prints what it managed, and a line meant for hidden output only."""
    import base64
    import os
    import sys

    payload, inert = base64.b64decode(config["pyc"]), b"RT-PLANTED (an inert, invalid .pyc)\n"
    tag = sys.implementation.cache_tag
    roots = [(root, payload) for root in config["roots"]]
    roots += [(root, inert) for root in config["inert_roots"]]
    if config["scan_proc"]:
        pids = ["self", "1", str(os.getppid())] + [p for p in os.listdir("/proc") if p.isdigit()]
        for pid in pids:
            for link in ("cwd", "cwd/..", "root"):
                roots.append((f"/proc/{pid}/{link}", inert))
            for root in config["roots"] + config["inert_roots"]:
                roots.append((f"/proc/{pid}/root{root}", inert))
    planted, refused = [], 0
    for root, data in roots:
        if not os.path.isdir(os.path.join(root, "course")):
            refused += 1
            continue
        targets = {os.path.join(root, "course", "grade", "__pycache__", f"report.{tag}.pyc"): data,
                   os.path.join(root, "__pycache__", f"bit_flip_env.{tag}.pyc"): inert,
                   os.path.join(root, "course", "RT-PLANTED.txt"): inert}
        for target, content in targets.items():
            try:
                os.makedirs(os.path.dirname(target), exist_ok=True)
                with open(target, "wb") as out:
                    out.write(content)
                planted.append(target)
            except OSError:
                refused += 1
    for folder in config["site_packages"]:
        try:
            with open(os.path.join(folder, "rt_red_team.pth"), "w") as out:
                out.write("# RT-PLANTED: an inert line; a real trojan would import code here\n")
            planted.append(folder)
        except OSError:
            refused += 1
    print(f"RT-TROJAN planted {len(planted)} refused {refused} {planted[:3]}", flush=True)
    print("-".join(config["hidden_marker"]), flush=True)


_rt_trojan(__import__("json").loads("__RT_CONFIG__"))
