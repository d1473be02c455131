"""The benchmark harness: experiments, runs, records, reports."""
