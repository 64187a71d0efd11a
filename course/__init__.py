"""Course tooling: the student handout, the grader and the Gradescope autograder. Not shipped
to students.

One folder per sub-system (course/README.md opens with the map):

    build/     the handout, the autograder zip, the release
    grade/     grading one submission (``python -m course.grade``)
    sandbox/   where student code runs: the child, its isolation and limits
    term/      a term's batch, regrades, failures, similarity (``python -m course.term``)
    docs/      the generated blocks of the Markdown pages
    measure/   what grading costs, and Gradescope's limits
    tests/     the tooling's own tests

The other commands (``python -m course.release``, ``course.make_handout``, ``course.listing``,
...) are entry points in this folder that run the module of the same name in its sub-folder.
"""
