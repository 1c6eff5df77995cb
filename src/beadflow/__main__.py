from beadflow.cli import main

main()
