"""Motion capture: the SITL wire format (wire.py) and its frame/unit conversions."""
