"""Course tooling: the student handout generator and the autograder. Not shipped to students.

Run each tool from the repository root:

    python -m course.make_handout           # dist/handout/ and dist/handout.zip
    python -m course.grade SUBMISSION       # results.json for one zip or folder
    python -m course.grade --batch FOLDER --release ZIP  # a term: scores.csv, students.csv
    python -m course.grade --list           # the table of the graded tests
    python -m course.term OUT               # tests.csv, the failure table, the version check
    python -m course.similarity OUT         # pairs of submissions ranked by similarity (copydetect)
    python -m course.one_slip --write       # course/README.md's table of what one slip costs
    python -m course.generated_docs         # README.md's flags table, from config.py
    python -m course.measure_grading        # wall time and peak memory of grading
    python -m course.gradescope_limits -- CMD  # CMD under 768 MB and half a CPU, measured
    python -m course.make_autograder        # dist/autograder.zip for Gradescope
    python -m course.release                # both, from one commit, stamped with its version
    python -m course.check_autograder       # setup.sh and run_autograder from a bare venv

Files, one idea each:
    markers.py         solution regions: parse, replace by the TODO stub, put back
    project_files.py   which files of the repository make up the assignment
    make_handout.py    writes the handout folder and zip
    submission.py      finds trainer.py and run_episode.py in a zip or folder
    changes.py         what a submitted file changes outside its TODO regions (syntax trees)
    sandbox.py         runs student code in a child process with time and memory limits
    isolation.py       what isolates that child (namespaces, a sandbox user) and sweeps it after
    launcher.py        the child's first program: builds its view of the machine, drops privileges
    probe.py           the child's side: calls the student's functions, records what happened
    graded_tests/      the graded tests: inputs for the probes and the checks of their records
                       (base.py the shared types, owners.py which test owns each rule)
    points.json        points and visibility of every graded test
    listing.py         the table of the graded tests and the staff page HIDDEN_TESTS.md
    grade.py           grades one submission or a folder of them
    report.py          results.json (Gradescope's format), the summary, the diffs, scores.csv
    version.py         the grader's version (the release's version.json) for every result
    term.py            a term's batch: export names, per-student rows, failures per test, diffs,
                       versions, grading with a release
    similarity.py      similarity of every pair of submissions, the starter as boilerplate
    one_slip.py        one-slip fills: what each costs, as course/README.md's table
    generated_docs.py  the generated blocks of the Markdown pages; README.md's flags table
    requirements.txt   what the staff tools need beyond the assignment's requirements.txt
    measure_grading.py what grading costs: wall time, CPU time, peak memory of the process tree
    gradescope_limits.py runs a command under Gradescope's smallest machine's limits (a cgroup)
    make_autograder.py the Gradescope autograder zip (setup.sh, run_autograder, the grader)
    autograder/        setup.sh and run_autograder, as Gradescope runs them
    check_autograder.py  proves setup.sh and run_autograder from nothing installed
    release.py         the handout and the autograder from one clean commit, stamped
    grading_summary.py HOMEWORK.md's grading table, generated from points.json
    STAFF.md           the staff guide: Gradescope settings, releases, regrades, bug reports
    RUBRIC.md          the rubric of the written questions
    tests/             the tooling's own tests (staff only; test_red_team.py attacks the grader)
"""
