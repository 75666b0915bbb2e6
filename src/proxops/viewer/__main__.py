from proxops.viewer.cli import main

main()
