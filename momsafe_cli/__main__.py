from momsafe_cli.cli import main

main()
