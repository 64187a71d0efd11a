"""Shared pytest settings of the public tests.

``@pytest.mark.student_code`` marks the tests that run code the students write (the TODO regions
of ``trainer.py`` and ``run_episode.py``). In the handout every marked test fails until the TODOs
are done, and every unmarked one passes: ``python -m pytest -m "not student_code"`` checks the
given code alone.
"""


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "student_code: runs the code students write (fails in the unfinished handout)"
    )
