"""The sessions the view and recording commands run: sources (serial ports, a recording's channels) through the rig
stream into the ribbon view, a recording or the live web view, with their loops, threads, timers and windows. They
join drivers, rig and viz, which no library room may do (viz never imports drivers), so they live with the command
line; each command parses and checks its options, then calls its session here (one module per job)."""
