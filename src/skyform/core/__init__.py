"""The data every stage shares: array aliases, parameters, the compiled-code decorator,
formation slots, the flown curve and the timed show."""
