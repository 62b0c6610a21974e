"""The FastAPI server: REST, websockets, the rig session thread and the viser scene."""
