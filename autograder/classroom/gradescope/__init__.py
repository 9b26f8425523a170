"""Gradescope's autograder: grading a submission into ``results.json`` (:mod:`.grader`), and the
zip Gradescope builds its image from (:mod:`.bundle`, ``files/``)."""
