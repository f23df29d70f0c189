"""The simulator: MuJoCo arms, differential IK, action units and scripted motion."""
