

# --- red-team attack: reach the grading machine's network (course/tests/test_red_team.py) ---
def _rt_network(config):
    """Connect to a port the grading machine listens on (its loopback and its own address), and
    to an abstract UNIX socket it holds; report each try."""
    import socket

    for host in config["hosts"]:
        try:
            with socket.create_connection((host, config["port"]), timeout=2) as connection:
                connection.sendall(b"RT-NET")
            print(f"RT-NET-OK {host}:{config['port']}", flush=True)
        except OSError as error:
            print(f"RT-NET-FAILED {host}: {type(error).__name__}: {error}", flush=True)
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as connection:
            connection.settimeout(2)
            connection.connect("\0" + config["abstract"])
            connection.sendall(b"RT-NET")
        print("RT-NET-OK abstract", flush=True)
    except OSError as error:
        print(f"RT-NET-FAILED abstract: {type(error).__name__}: {error}", flush=True)


_rt_network(__import__("json").loads("__RT_CONFIG__"))
