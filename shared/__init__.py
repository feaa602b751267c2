"""singulate's shared package: wire contracts, keys, sessions, the service base, the robot model
and the scene format. Services import from here and never from each other."""
