Header header
float64 lfSpeed
float64 rfSpeed
float64 lbSpeed
float64 rbSpeed
