"""The camera-in-the-loop sensor: render the target, detect its markers, measure the position."""
