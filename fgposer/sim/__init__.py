"""Simulation: motions of the body model and the sensors that would have seen them."""
