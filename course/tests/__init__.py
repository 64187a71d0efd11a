"""Tests of the course tooling (the handout builder, the grader, the term tools): staff only."""
