"""`python3 -m swarm_robot EXAMPLE ...`: runs one of the package's robots
(`formation`, `aggregation`, `walker`), as `python3 -m swarm_robot.EXAMPLE` does."""

import sys

EXAMPLES = ("formation", "aggregation", "walker")


def main():
    if len(sys.argv) < 2 or sys.argv[1] not in EXAMPLES:
        print(f"usage: python3 -m swarm_robot {{{','.join(EXAMPLES)}}} (started by `swarm run --agent`)", file=sys.stderr)
        sys.exit(2)
    name = sys.argv.pop(1)
    if name == "formation":
        from .formation import main as run
    elif name == "walker":
        from .walker import main as run
    else:
        from .aggregation import main as run
    run()


if __name__ == "__main__":
    main()
