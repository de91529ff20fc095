from sufia.cli.main import main

main()
