"""The flight runtime: wires the mocap input, the pure flight logic and the vehicle links together."""
