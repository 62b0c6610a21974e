"""Names the rosbag import and its command-line options share (no reader imported)."""

from __future__ import annotations

NO_TOPIC = "none"  # --mag-topic none: the bag has several, use none
