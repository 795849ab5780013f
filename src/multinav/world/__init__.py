"""The world: vehicle dynamics, collision geometry and scenario samplers."""
