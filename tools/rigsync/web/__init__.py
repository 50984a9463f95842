"""rigsync-web: the read-only status page of the rig (state model in state.py, HTTP and SSE in server.py)."""
