"""Vision on the robot (thesis 4.2.3 and 5.2.1): the camera model, obstacle
classification and the recognition and relative localisation of other robots."""
