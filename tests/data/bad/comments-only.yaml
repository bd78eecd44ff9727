# a scenario still to be written

# name: tonight
