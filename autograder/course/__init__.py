"""The course: its folders and assignment, the release and the answer key, the student bundle,
the graded tasks and their pass marks, and the catalogues of known bugs and broken hand-ins.

The lowest layer of the grader: grading and the class read it; it imports neither.
"""
