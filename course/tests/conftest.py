"""The tooling's tests share the public tests' settings (MuJoCo's headless backend)."""

import tests.conftest  # noqa: F401
