Header header
string sender
float64 throttle
float64 steering
float64 frontBrake
