-- drop_names: delete the rows of batch $1 whose file name is in the list $2.
delete from manifest
where batch_id = $1
    and list_contains($2, source_name)
