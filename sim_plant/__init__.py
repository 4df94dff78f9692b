"""sim_plant: the simulated wheelchair (motors, chair body, encoders, gyro) and its faults."""
