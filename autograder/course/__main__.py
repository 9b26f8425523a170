"""``python -m autograder.course release|solutions|check``: see :mod:`autograder.course.upkeep`."""

from autograder.course.upkeep import main

raise SystemExit(main())
