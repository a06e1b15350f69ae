"""Recordings: the MCAP format (writer, reader, schemas) and the LeRobot export."""
