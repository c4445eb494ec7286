"""The co-simulation master, SSP handling and the ``auv-cosim`` command-line tool."""
