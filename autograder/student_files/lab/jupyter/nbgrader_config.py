# nbgrader settings of a student's environment, read wherever a notebook is validated.
c = get_config()  # noqa: F821 (provided by nbgrader)

# The notebooks' training cells take one to four minutes on a laptop; nbgrader's default of 30 s
# would stop them, and Validate would report tasks that are in fact fine. The grader's is the same.
c.Execute.timeout = 600
c.Execute.interrupt_on_timeout = True
