"""Example losses, each registered when its module is imported (the config's ``imports`` list)."""
