"""singulate's command line: the launcher and the tools that talk to a running stack."""
