"""``vla0-data validate``: replay decoded actions on a simulated arm and judge what the codec cost.

``run`` is the job (episodes in, report out), ``replay`` drives the arm, ``metrics`` compares two
replays, ``checks`` points at the cause of a failure, ``plot`` draws the figure.
"""
