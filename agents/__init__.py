"""The robot side of tfa-swarm: the pure TFA control law and the agent process shell."""
