"""Building what ships: the handout, the autograder zip, the release."""
