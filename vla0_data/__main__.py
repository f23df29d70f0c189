from vla0_data.cli.app import main

main()
