"""The ground station: live view, MCAP recording and replay, web dashboard, plots, commands."""
