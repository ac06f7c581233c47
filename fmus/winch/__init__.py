"""Winch FMU: closed-loop reel-out speed and reeled-out length (section 2.1)."""
