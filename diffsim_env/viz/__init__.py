"""Plots, MeshCat animations and rgb frames of simulations."""
