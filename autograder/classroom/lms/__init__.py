"""A term on a learning-management system: each LMS's layouts, hand-ins in, grades and feedback out,
the grades a regrade moved (``python -m autograder.classroom.lms``, :mod:`.cli`)."""
