"""The test processes run with the settings of the ``taskpose`` command (``taskpose.runtime``),
as the command's subprocesses in these tests do: both sides compile numba's kernels alike."""
from taskpose.runtime import configure_process

configure_process()
