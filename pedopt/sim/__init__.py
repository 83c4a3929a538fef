"""The test rig and the batched bending simulator."""
