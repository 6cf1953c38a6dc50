"""Where a contact touched the robot: link surfaces and the contact's estimate from the sensors'
residuals."""
