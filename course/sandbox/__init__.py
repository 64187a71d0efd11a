"""Where student code runs: the child process, its isolation and limits."""
