"""From a plan to a flight: smoothing, the speed profile, shortcuts and relaxation, time laws,
takeoff and landing, the segment fit, and how well it flies."""
