"""The dashboard's modal screens: emergency-stop confirmation and the G-code console."""
