"""polarstar application shell: command line, CSV files, the real-time loop and the dashboard."""
