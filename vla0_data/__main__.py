from vla0_data.cli.entry import main

main()
