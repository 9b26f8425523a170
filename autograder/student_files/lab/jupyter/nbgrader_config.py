# nbgrader settings of a student's environment, read wherever a notebook is validated.
c = get_config()  # noqa: F821 (provided by nbgrader)

# The notebooks' training cells take about a minute on a laptop; nbgrader's default of 30 s
# would stop them, and Validate would report tasks that are in fact fine.
c.Execute.timeout = 300
c.Execute.interrupt_on_timeout = True
