# nbgrader settings of a student's environment, read wherever a notebook is validated.
c = get_config()  # noqa: F821 (provided by nbgrader)

# The notebooks' training cells take one to four minutes on a laptop; nbgrader's default of 30 s
# would stop them, and Validate would report tasks that are in fact fine. The grader's is the same.
c.Execute.timeout = 600
c.Execute.interrupt_on_timeout = True

# The kernel Validate starts talks to nbgrader over local TCP; unencrypted, the kernel warns about
# it in Validate's output. The kernel spec declares CurveZMQ support, so encrypt instead, where
# this machine's zmq has it (jupyter_client refuses the setting otherwise).
import zmq  # noqa: E402

if zmq.has("curve"):
    c.KernelManager.transport_encryption = "auto"
