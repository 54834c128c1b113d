"""The simulated work cell: scene, controller, reward, environment."""
