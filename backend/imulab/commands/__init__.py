"""The CLI's commands, one module per area; `imulab.cli` parses and dispatches."""
