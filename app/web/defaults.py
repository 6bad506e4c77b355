"""The server's defaults, in one light module (the command line, the Python API and the server
read them; importing it imports nothing)."""

DEFAULT_HOST = "127.0.0.1"  # this machine only: viser's own default, 0.0.0.0, would expose the app
DEFAULT_PORT = 8080  # or the next free one when no port was asked for
LOCAL_HOSTS = frozenset({"127.0.0.1", "localhost", "::1"})  # loopback: everyone steers
MAX_VIEWERS_DEFAULT = 32
MAX_VIEWERS_RANGE = (1, 256)
