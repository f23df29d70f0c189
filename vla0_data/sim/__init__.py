"""Simulation: MuJoCo arms, replay of action sequences, and the checks of `vla0-data validate`."""
