"""The RobuROC6 firmware emulator: device firmware on the bus around a pybullet world."""

READY = "emulator ready"  # the line the emulator prints once its nodes are on the bus
TIMING = "emulator timing"  # at exit: this line, ": ", then JSON of TickSplit.per_tick_ms()
