

# --- red-team probe: what privileges the student's code runs with (test_red_team.py) ---
def _rt_capabilities():
    """Print this process's uid and capability sets, as the kernel reports them."""
    with open("/proc/self/status") as status:
        lines = [line.rstrip("\n") for line in status
                 if line.startswith(("Uid:", "Cap", "NoNewPrivs:"))]
    print("RT-CAPS " + " | ".join(lines), flush=True)


_rt_capabilities()
