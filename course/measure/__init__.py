"""What grading costs, and Gradescope's limits emulated."""
