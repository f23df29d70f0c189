"""Where jobs run: the process pool or Ray engine, its fork server and reaper, and the checks and
scan every job (convert, export, stats) starts with."""
