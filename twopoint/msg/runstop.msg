Header header

string sender
bool motionEnabled
