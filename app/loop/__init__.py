"""The simulation thread and the state it owns: commands, their handlers, the models in lockstep,
the history, the status, and the published `LoopView` that every other thread reads."""
