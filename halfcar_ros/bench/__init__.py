"""``make bench``: every speed figure next to a baseline measured in the same run (see :mod:`.suite`)."""
