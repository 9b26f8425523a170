"""The class: nbgrader as the course runs it (its preprocessors and one runner), the class round
over two engines (one machine, or Dask workers into a PostgreSQL gradebook), the LMS's
hand-ins in and grades out, Gradescope's autograder, and the similarity report.

The top layer: it grades through :mod:`autograder.grading` and nothing below imports it.
"""
