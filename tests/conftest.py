"""What every test process needs before its first test.

A test runner started as a background job of a non-interactive shell (``cmd &``, as a CI
script may) inherits SIGINT ignored, and so would every process the Ctrl-C tests start:
Python installs its KeyboardInterrupt handler only over the default disposition, and an
ignored signal stays ignored across exec. Those tests send a real SIGINT and check what a
user's Ctrl-C does, so the runner restores Python's own handler (an exec'd child then
starts from the default disposition and installs it too).
"""

import signal

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
