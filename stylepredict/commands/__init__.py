"""CLI command modules, one per area; see ``stylepredict.cli``."""
