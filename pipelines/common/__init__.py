"""What every stage may use, whatever its work: the device (device), torch threads and how idle ones wait
(threads), glibc's malloc thresholds (memory), and the errors of the pipelines' own files (errors); and the
machinery the `oar` commands of cli.py are made with (commands)."""
