"""``python -m autograder.classroom.gradescope run|warm|build``: see :mod:`autograder.classroom.gradescope.grader`."""

from autograder.classroom.gradescope.grader import main

raise SystemExit(main())
