"""What every bench command shares: thread pinning, progress, errors, command-line options
and the output rule. Generic file helpers (atomic writes, text files) are calib's
(calib.files.atomic, calib.files.textfile), which the bench uses rather than duplicates."""
