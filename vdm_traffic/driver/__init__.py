"""Driver model: longitudinal speed tracking, lateral path tracking, actuator limits."""
