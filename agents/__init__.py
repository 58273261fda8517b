"""The running things: reader drivers, object, context, history, floor and location agents, the CLI."""
