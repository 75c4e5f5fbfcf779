from momsafe_cli.cli import main

if __name__ == "__main__":  # spawned worker processes (Dask, process pools) re-import this
    main()
