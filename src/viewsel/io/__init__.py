"""Files: atomic and staged writes, the artifact readers and writers, their formats, the one user-facing error type, media encoding."""
