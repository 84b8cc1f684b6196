"""``python -m cornermine``."""

from cornermine.cli.main import run

if __name__ == "__main__":
    run()
