"""``python -m autograder.classroom``: the class round, see :mod:`autograder.classroom.class_round`."""

from autograder.classroom.class_round import main

raise SystemExit(main())
