"""Real-time controllers (feedforward + PID, friction compensation, DOB, ARC) and controller node (seed ch. 6-7)."""
