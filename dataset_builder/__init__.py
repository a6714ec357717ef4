"""Simulation to LeRobotDataset: world, tasks, language, recorder, validation."""
