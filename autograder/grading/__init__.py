"""Grading one hand-in: the trusted harness and its pytest plugin, the sandboxed worker and the
wire between them, the sandboxes (the worker's and the autograde kernel's), the hidden checks,
a hand-in's structure repaired, and what each grade was made with.

It reads the course (tasks, pass marks) and knows nothing of the class, the LMS or Gradescope.
Nothing here is imported on import of this package: the sandboxed worker sees only its own
two modules of it.
"""
