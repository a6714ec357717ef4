"""A stand-in Hugging Face Hub on loopback for offline upload/download tests (see `server.py`)."""
