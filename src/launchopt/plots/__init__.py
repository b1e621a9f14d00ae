"""Pictures: throws (the machine, the flight, phase portraits, energies) and studies (maps,
curves, firing tables). The only package that imports matplotlib, always through its object
API (no pyplot, no global state)."""

from .throw import plot_energy, plot_forces, plot_phase_portraits, plot_trajectory, save_throw_plots

__all__ = ["plot_energy", "plot_forces", "plot_phase_portraits", "plot_trajectory", "save_throw_plots"]
