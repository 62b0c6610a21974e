"""The run engine above acquisition, storage and jobs: a rig session that runs sweeps as jobs,
stores their documents and keeps the live view fed. The server and the CLI call it; the
packages below never import it."""
