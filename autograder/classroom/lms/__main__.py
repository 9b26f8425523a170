"""``python -m autograder.classroom.lms``: see :mod:`autograder.classroom.lms.cli`."""

from autograder.classroom.lms.cli import main

raise SystemExit(main())
